#include "hbrb/core/scoring.h"

#include <cfloat>
#include <cmath>

#include "hbrb/util/error.h"

namespace hbrb {

namespace {

// Sums term(v_i, w_i) over the words present in both vectors, in increasing
// word order. The merge advances both cursors without data-dependent branches
// and adds +0.0 where the ids differ: adding +0.0 to a sum that started at
// +0.0 leaves it unchanged, so the result equals the branching merge bit for
// bit.
template <typename Term>
double SumOverCommonWords(const BowVector& a, const BowVector& b, Term term) {
  double score = 0;
  std::size_t i = 0, j = 0;
  const std::size_t na = a.size(), nb = b.size();
  while (i < na && j < nb) {
    const WordId wa = a[i].word, wb = b[j].word;
    const double t = term(a[i].value, b[j].value);
    score += wa == wb ? t : 0.0;
    i += wa <= wb;
    j += wb <= wa;
  }
  return score;
}

double KullbackLeibler(const BowVector& a, const BowVector& b) {
  // log(DBL_EPSILON): the penalty for a word of `a` missing from `b`.
  const double log_eps = std::log(DBL_EPSILON);
  double score = 0;
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const double vi = a[i].value, wi = b[j].value;
    if (a[i].word == b[j].word) {
      if (vi != 0 && wi != 0) score += vi * std::log(vi / wi);
      ++i;
      ++j;
    } else if (a[i].word < b[j].word) {
      score += vi * (std::log(vi) - log_eps);
      ++i;
    } else {
      ++j;
    }
  }
  for (; i < a.size(); ++i) {
    if (a[i].value != 0) score += a[i].value * (std::log(a[i].value) - log_eps);
  }
  return score;
}

}  // namespace

double Score(const BowVector& a, const BowVector& b, ScoringType type) {
  switch (type) {
    case ScoringType::kL1: {
      const double sum = SumOverCommonWords(
          a, b, [](double v, double w) { return std::fabs(v - w) - std::fabs(v) - std::fabs(w); });
      return -sum / 2.0;
    }
    case ScoringType::kL2: {
      const double dot = SumOverCommonWords(a, b, [](double v, double w) { return v * w; });
      return dot >= 1 ? 1.0 : 1.0 - std::sqrt(1.0 - dot);
    }
    case ScoringType::kChiSquare: {
      const double sum = SumOverCommonWords(
          a, b, [](double v, double w) { return v + w != 0.0 ? v * w / (v + w) : 0.0; });
      return 2.0 * sum;
    }
    case ScoringType::kKL:
      return KullbackLeibler(a, b);
    case ScoringType::kBhattacharyya:
      return SumOverCommonWords(a, b, [](double v, double w) { return std::sqrt(v * w); });
    case ScoringType::kDotProduct:
      return SumOverCommonWords(a, b, [](double v, double w) { return v * w; });
  }
  throw Error(ErrorCode::kInvalidArgument,
              "scoring type " + std::to_string(static_cast<int>(type)) + " out of range 0..5");
}

void NormalizeForScoring(BowVector* v, ScoringType type) {
  if (type == ScoringType::kDotProduct) return;
  double norm = 0;
  if (type == ScoringType::kL2) {
    for (const BowEntry& e : *v) norm += e.value * e.value;
    norm = std::sqrt(norm);
  } else {
    for (const BowEntry& e : *v) norm += std::fabs(e.value);
  }
  if (norm > 0) {
    for (BowEntry& e : *v) e.value /= norm;
  }
}

}  // namespace hbrb
