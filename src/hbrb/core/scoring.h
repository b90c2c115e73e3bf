// Similarity scores between two bag-of-words vectors, as DBoW2 defines them.
#pragma once

#include "hbrb/core/types.h"

namespace hbrb {

// Score of two vectors normalised as Transform normalises them for `type`.
// The sums run over words present in both vectors in increasing word order
// (KL also over words of `a` missing from `b`), so results are bit-identical to
// DBoW2's for the same inputs.
double Score(const BowVector& a, const BowVector& b, ScoringType type);

// Normalises a vector in place by the norm `type` uses (L1, L2 or none).
void NormalizeForScoring(BowVector* v, ScoringType type);

}  // namespace hbrb
