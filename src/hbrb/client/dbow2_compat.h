// A vocabulary with DBoW2's interface, so that ORB-SLAM2/3 (or any system
// built on DBoW2's TemplatedVocabulary<cv::Mat, FORB>) uses hbrb by swapping
// one type: transform() fills DBoW2's BowVector and FeatureVector, score()
// compares two of them, size() counts the words. C++11.
//
// The words come either from a vocabulary file loaded here (any format hbrb
// reads: ORBvoc.txt, the .bin format, DBoW2/3 YAML, FBoW, native) or from
// hbrb_server over a Connection, which pins the served vocabulary: an answer
// of another vocabulary throws VocabularyChangedError. Both give the maps
// DBoW2 gives for the same tree. score() is computed locally in both cases
// (DBoW2's formulas, bit-identical results); it needs only the scoring type.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hbrb/client/connection.h"
#include "hbrb/client/dbow2_types.h"
#include "hbrb/util/error.h"

namespace hbrb {
namespace dbow2 {

// Packs one descriptor per element (a 1 x 32 CV_8U cv::Mat, as ORB-SLAM's
// Converter::toDescriptorVector makes them, or anything with rows, cols,
// elemSize() and data) into n x 32 bytes. Throws Error (kInvalidArgument)
// naming the element that is not one 32-byte row.
template <class Mat>
std::vector<unsigned char> PackDescriptorRows(const std::vector<Mat>& rows) {
  std::vector<unsigned char> packed;
  packed.reserve(rows.size() * 32);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const Mat& row = rows[i];
    if (row.rows != 1 || static_cast<std::size_t>(row.cols) * row.elemSize() != 32) {
      throw Error(ErrorCode::kInvalidArgument,
                  "descriptor " + std::to_string(i) + ": " + std::to_string(row.rows) + " x " +
                      std::to_string(row.cols) + " of " + std::to_string(row.elemSize()) +
                      " bytes, not one row of 32 bytes");
    }
    const unsigned char* data = reinterpret_cast<const unsigned char*>(row.data);
    packed.insert(packed.end(), data, data + 32);
  }
  return packed;
}

class Vocabulary {
 public:
  // An empty vocabulary: load one, or use Remote().
  Vocabulary();
  // Words from hbrb_server (the connection's pinned vocabulary).
  static Vocabulary Remote(const client::Connection& connection);
  // Words from a file (throws Error naming the file).
  static Vocabulary FromFile(const std::string& path);

  // DBoW2 / ORB-SLAM: loads a vocabulary file of any format hbrb reads;
  // false (and the reason in last_error()) when it cannot.
  bool loadFromTextFile(const std::string& path);
  const std::string& last_error() const { return last_error_; }

  bool empty() const;
  bool remote() const;
  // Number of words.
  unsigned int size() const;
  int getBranchingFactor() const;
  int getDepthLevels() const;
  ScoringType getScoringType() const;
  WeightingType getWeightingType() const;
  // The checksum of the tree (remote: the pinned one).
  std::uint32_t checksum() const;

  // DBoW2's transform of n packed descriptors (n x 32 bytes). Remote: one
  // Transform call; throws VocabularyChangedError when the server answered
  // with another vocabulary, RpcError (an Error) when the call failed.
  void transform(const unsigned char* descriptors, std::size_t n,
                 std::map<WordId, WordValue>& v) const;
  // With the feature vector: features grouped by the node `levelsup` levels
  // above the leaves (ORB-SLAM passes 4).
  void transform(const unsigned char* descriptors, std::size_t n, std::map<WordId, WordValue>& v,
                 std::map<NodeId, std::vector<unsigned int> >& fv, int levelsup) const;
  // DBoW2's signatures: one cv::Mat row per feature.
  template <class Mat>
  void transform(const std::vector<Mat>& features, std::map<WordId, WordValue>& v) const {
    const std::vector<unsigned char> packed = PackDescriptorRows(features);
    transform(packed.data(), features.size(), v);
  }
  template <class Mat>
  void transform(const std::vector<Mat>& features, std::map<WordId, WordValue>& v,
                 std::map<NodeId, std::vector<unsigned int> >& fv, int levelsup) const {
    const std::vector<unsigned char> packed = PackDescriptorRows(features);
    transform(packed.data(), features.size(), v, fv, levelsup);
  }

  // DBoW2's score of two vectors made by this vocabulary, by its scoring type.
  double score(const std::map<WordId, WordValue>& a, const std::map<WordId, WordValue>& b) const;

  class Impl;

 private:
  explicit Vocabulary(std::shared_ptr<const Impl> impl);
  const Impl& checked() const;
  std::shared_ptr<const Impl> impl_;
  std::string last_error_;
};

}  // namespace dbow2
}  // namespace hbrb
