// DBoW2's vector and enum types as hbrb's public C++11 headers use them.
// BowVector and FeatureVector are DBoW2's containers themselves (DBoW2 derives
// its classes from these maps), so DBoW2's own BowVector and FeatureVector
// bind to every parameter taking them.
#pragma once

#include <map>
#include <vector>

namespace hbrb {
namespace dbow2 {

typedef unsigned int WordId;                                         // DBoW2::WordId.
typedef double WordValue;                                            // DBoW2::WordValue.
typedef unsigned int NodeId;                                         // DBoW2::NodeId.
typedef std::map<WordId, WordValue> BowVector;                       // Word -> weight.
typedef std::map<NodeId, std::vector<unsigned int> > FeatureVector;  // Node -> feature indices.

// DBoW2's enums, with DBoW2's values.
enum WeightingType { TF_IDF = 0, TF = 1, IDF = 2, BINARY = 3 };
enum ScoringType {
  L1_NORM = 0,
  L2_NORM = 1,
  CHI_SQUARE = 2,
  KL = 3,
  BHATTACHARYYA = 4,
  DOT_PRODUCT = 5
};

}  // namespace dbow2
}  // namespace hbrb
