#include "hbrb/core/types.h"

#include <bit>
#include <cstring>

#include "hbrb/util/error.h"

namespace hbrb {

namespace {
constexpr const char* kScoringNames[] = {"l1",         "l2", "chi-square", "kl", "bhattacharyya",
                                         "dot-product"};
constexpr const char* kWeightingNames[] = {"tf-idf", "tf", "idf", "binary"};
}  // namespace

const char* ScoringName(ScoringType scoring) {
  int i = static_cast<int>(scoring);
  return i >= 0 && i < 6 ? kScoringNames[i] : "unknown";
}

const char* WeightingName(WeightingType weighting) {
  int i = static_cast<int>(weighting);
  return i >= 0 && i < 4 ? kWeightingNames[i] : "unknown";
}

ScoringType ParseScoring(const std::string& name) {
  for (int i = 0; i < 6; ++i) {
    if (name == kScoringNames[i]) return static_cast<ScoringType>(i);
  }
  throw Error(ErrorCode::kInvalidArgument,
              "unknown scoring type '" + name +
                  "' (expected l1, l2, chi-square, kl, bhattacharyya or dot-product)");
}

WeightingType ParseWeighting(const std::string& name) {
  for (int i = 0; i < 4; ++i) {
    if (name == kWeightingNames[i]) return static_cast<WeightingType>(i);
  }
  throw Error(ErrorCode::kInvalidArgument,
              "unknown weighting type '" + name + "' (expected tf-idf, tf, idf or binary)");
}

}  // namespace hbrb
