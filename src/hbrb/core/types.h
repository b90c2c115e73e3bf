// Basic vocabulary types shared by every module: descriptors, ids, enums and
// the sparse bag-of-words and feature vectors.
#pragma once

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace hbrb {

// Bytes in one ORB descriptor (256 bits).
inline constexpr std::size_t kDescriptorBytes = 32;

// One packed 256-bit binary descriptor. Bit j of byte b is dimension 8*b + j,
// most significant bit first, as DBoW2 unpacks them.
using Descriptor = std::array<std::uint8_t, kDescriptorBytes>;

// Node ids follow DBoW2: the root is node 0; word ids count leaves from 0.
using NodeId = std::uint32_t;
using WordId = std::uint32_t;

// Values and order match DBoW2, the ORB-SLAM fork and DBoW3.
enum class ScoringType : int {
  kL1 = 0,
  kL2 = 1,
  kChiSquare = 2,
  kKL = 3,
  kBhattacharyya = 4,
  kDotProduct = 5,
};

enum class WeightingType : int {
  kTfIdf = 0,
  kTf = 1,
  kIdf = 2,
  kBinary = 3,
};

// Lowercase names ("l1", "tf-idf", ...) used by the CLIs and the proto layer.
const char* ScoringName(ScoringType scoring);
const char* WeightingName(WeightingType weighting);
// Parses a name as printed by ScoringName/WeightingName; throws Error
// (kInvalidArgument) naming the accepted values otherwise.
ScoringType ParseScoring(const std::string& name);
WeightingType ParseWeighting(const std::string& name);

// One word of a bag-of-words vector.
struct BowEntry {
  WordId word = 0;   // Word id.
  double value = 0;  // Accumulated (and normalised) weight.
  bool operator==(const BowEntry&) const = default;
};

// Sparse bag-of-words vector, sorted by word id, no duplicate ids.
using BowVector = std::vector<BowEntry>;

// The features of one image grouped under one tree node.
struct FeatureNode {
  NodeId node = 0;                      // Node id (DBoW2 numbering).
  std::vector<std::uint32_t> features;  // Indices of the features, ascending.
  bool operator==(const FeatureNode&) const = default;
};

// Sparse feature vector, sorted by node id.
using FeatureVector = std::vector<FeatureNode>;

// Hamming distance between two packed descriptors: the one scalar Hamming
// distance (portable code; inline, so the scalar reference kernel and the
// loop detector's matcher pay no call per descriptor).
inline int HammingDistance(const std::uint8_t* a, const std::uint8_t* b) {
  int distance = 0;
  for (std::size_t i = 0; i < kDescriptorBytes; i += 8) {
    std::uint64_t x;
    std::uint64_t y;
    std::memcpy(&x, a + i, 8);
    std::memcpy(&y, b + i, 8);
    distance += std::popcount(x ^ y);
  }
  return distance;
}

}  // namespace hbrb
