// The one set of limits on vocabulary trees: what hbrb trains, loads, writes
// and serves. A writer refuses what its reader (or ORB-SLAM's) would refuse,
// with an error naming the format and the limit.
#pragma once

#include <cstdint>

namespace hbrb {

// Branching factor k of any tree hbrb builds or loads. Training labels are
// bytes, hence 255; a loaded tree may have k = 0 (a lone root) or 1.
inline constexpr int kMaxBranching = 255;
// Least branching factor the trainer accepts.
inline constexpr int kMinTrainBranching = 2;
// Depth L (levels below the root) of any tree hbrb builds or loads.
inline constexpr int kMinDepth = 1;
inline constexpr int kMaxDepth = 10;
// Words of any vocabulary (and so word ids of any bag of words a place
// database stores): 2^24, sixteen times a k = 10, L = 6 tree.
inline constexpr std::uint32_t kMaxWords = std::uint32_t{1} << 24;
// Largest ScoringType and WeightingType values (DBoW2's enums, 0-based).
inline constexpr int kMaxScoringType = 5;
inline constexpr int kMaxWeightingType = 3;

// ORB-SLAM's loader (DBoW2's TemplatedVocabulary::loadFromTextFile and the
// binary loader built on it) refuses a header with k outside 0..20 or L
// outside 1..10, so the ORB-SLAM text and binary formats hold no more.
inline constexpr int kOrbSlamMaxBranching = 20;
inline constexpr int kOrbSlamMaxDepth = 10;

}  // namespace hbrb
