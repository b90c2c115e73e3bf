// ORB-SLAM's KeyFrameDatabase kept by hbrb_server, with the calls of
// ORB-SLAM's (add, erase, clear, DetectLoopCandidates,
// DetectRelocalizationCandidates) and one that does a keyframe's whole work in
// one round trip. C++11.
//
// The covisibility graph stays with the caller: the server finds the
// keyframes sharing words with the query and scores those sharing enough
// (ORB-SLAM's steps 1-2); this library then accumulates each candidate's
// score over its best 10 covisible keyframes, asked of `covisibles` at that
// moment, and keeps the groups above 0.75 x the best (steps 3-4), exactly as
// ORB-SLAM's KeyFrameDatabase (docs/algorithms.md section 5).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hbrb/client/connection.h"
#include "hbrb/client/dbow2_types.h"

namespace hbrb {
namespace client {

typedef std::uint64_t KeyFrameId;  // The caller's keyframe id (ORB-SLAM's KeyFrame::mnId).

// The best covisible keyframes of a keyframe, best first, as ORB-SLAM's
// KeyFrame::GetBestCovisibilityKeyFrames(10) gives them (the first 10 are used).
typedef std::function<std::vector<KeyFrameId>(KeyFrameId)> BestCovisibles;

struct ProcessKeyFrameOptions {
  int levelsup = 4;           // FeatureVector level (ORB-SLAM: 4); 0 to 10.
  bool with_features = true;  // Return the FeatureVector.
  bool add = true;            // Add the keyframe after its loop query.
  // Take min_score as ORB-SLAM's LoopClosing does: the lowest score between
  // the keyframe and its connected keyframes held, at most 1. Else min_score.
  bool min_score_from_connected = true;
  float min_score = 0;  // Used when min_score_from_connected is false; >= 0.
  // Throws Error (kInvalidArgument) naming the field.
  void Check() const;
};

// What one ProcessKeyFrame answers.
struct ProcessedKeyFrame {
  dbow2::BowVector bow;                     // The keyframe's bag of words.
  dbow2::FeatureVector features;            // Its feature vector (with_features).
  float min_score = 1;                      // The minimum score applied.
  std::vector<KeyFrameId> loop_candidates;  // ORB-SLAM's DetectLoopCandidates.
  bool added = false;                       // The keyframe is in the database now.
};

class KeyFrameDatabaseClient {
 public:
  // The server's keyframe database `name`, created when absent. Throws
  // VocabularyChangedError when it exists for another vocabulary than the
  // connection's pinned one.
  KeyFrameDatabaseClient(const Connection& connection, const std::string& name);
  ~KeyFrameDatabaseClient();

  const std::string& name() const { return name_; }

  void add(KeyFrameId id, const dbow2::BowVector& bow);
  void erase(KeyFrameId id);
  void clear();
  // Keyframes held.
  std::size_t size() const;
  // Removes the database from the server (needs the admin role).
  void drop();

  // ORB-SLAM's DetectLoopCandidates(pKF, minScore): `connected` are the
  // keyframe's connected keyframes (excluded, as is `keyframe` itself).
  std::vector<KeyFrameId> DetectLoopCandidates(KeyFrameId keyframe, const dbow2::BowVector& bow,
                                               const std::vector<KeyFrameId>& connected,
                                               float min_score, const BestCovisibles& covisibles);
  // ORB-SLAM's DetectRelocalizationCandidates(F).
  std::vector<KeyFrameId> DetectRelocalizationCandidates(const dbow2::BowVector& bow,
                                                         const BestCovisibles& covisibles);

  // One round trip per keyframe: transforms n packed descriptors (n x 32
  // bytes), finds the loop candidates (excluding `connected`), adds the
  // keyframe (unless !options.add) and returns bag, features and candidates.
  ProcessedKeyFrame ProcessKeyFrame(
      KeyFrameId id, const unsigned char* descriptors, std::size_t n,
      const std::vector<KeyFrameId>& connected, const BestCovisibles& covisibles,
      const ProcessKeyFrameOptions& options = ProcessKeyFrameOptions());

 private:
  Connection connection_;
  std::string name_;
};

}  // namespace client
}  // namespace hbrb
