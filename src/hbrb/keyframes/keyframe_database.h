// ORB-SLAM's keyframe database (ORB-SLAM2 KeyFrameDatabase, the same in
// ORB-SLAM3 for loop and relocalisation candidates; docs/algorithms.md
// section 5), split where the covisibility graph enters:
//
//  - KeyFrameDatabase holds the keyframes' bags of words in an inverted file
//    and answers steps 1 and 2 of a query: the keyframes sharing words with
//    the query (minus an excluded set), counted, and those sharing more than
//    int(0.8f x the largest count) scored.
//  - SelectLoopCandidates / SelectRelocalizationCandidates are steps 3 and 4:
//    accumulation over each candidate's best covisible keyframes and the
//    0.75 x best retention. They take the covisibility graph as a function,
//    because the graph is the SLAM system's state (it changes as it maps):
//    the server answers steps 1-2, the client library runs 3-4 against its
//    own graph at the moment of the query, as ORB-SLAM does.
//
// Scores are floats, as in ORB-SLAM, so that every threshold compares the
// same numbers ORB-SLAM compares.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "hbrb/core/types.h"

namespace hbrb::keyframes {

// A keyframe's id, chosen by the client (ORB-SLAM's KeyFrame::mnId).
using KeyFrameId = std::uint64_t;

// What one database may hold. Every number a client sends is checked against
// these before anything is stored.
struct KeyFrameDatabaseLimits {
  std::size_t max_keyframes = std::size_t{1} << 20;           // Keyframes held at once.
  std::size_t max_words_per_keyframe = std::size_t{1} << 16;  // Words of one bag.
  std::size_t max_postings = std::size_t{1} << 26;            // Words summed over all held bags.
  std::size_t max_excluded = std::size_t{1} << 16;            // Ids excluded from one query.
  // Throws Error (kInvalidArgument) naming a limit that is 0.
  void Check() const;
};

// A keyframe of step 2: it shares more than the minimum number of words.
struct ScoredKeyFrame {
  KeyFrameId id = 0;
  std::uint32_t common_words = 0;  // Words shared with the query.
  float score = 0;                 // score(query, keyframe), as ORB-SLAM's float.
  bool operator==(const ScoredKeyFrame&) const = default;
};

// The answer of steps 1 and 2.
struct SharingKeyFrames {
  std::uint32_t max_common_words = 0;  // Largest count of step 1 (0: nothing shares a word).
  std::uint32_t min_common_words = 0;  // int(0.8f x max_common_words).
  // Keyframes with more than min_common_words shared words, in ORB-SLAM's
  // order: by the first query word (in increasing word id) they share, then
  // by order of addition.
  std::vector<ScoredKeyFrame> scored;
};

class KeyFrameDatabase {
 public:
  // `scoring` scores the bags (the vocabulary's scoring type).
  explicit KeyFrameDatabase(ScoringType scoring, KeyFrameDatabaseLimits limits = {});

  // Adds a keyframe. Throws Error: kAlreadyExists for an id held,
  // kInvalidArgument for a bag that is not sorted without duplicates,
  // kResourceExhausted beyond a limit. Nothing changes on error.
  void Add(KeyFrameId id, BowVector bow);
  // Removes a keyframe; throws Error (kNotFound) when it is not held.
  void Erase(KeyFrameId id);
  void Clear();

  std::size_t size() const { return slot_of_.size(); }
  std::size_t postings() const { return postings_; }
  ScoringType scoring() const { return scoring_; }
  const KeyFrameDatabaseLimits& limits() const { return limits_; }
  // The bag of a held keyframe, or null.
  const BowVector* Find(KeyFrameId id) const;

  // Steps 1 and 2 for a query bag: keyframes in `excluded` are not counted
  // (ORB-SLAM excludes the query keyframe and its connected keyframes for
  // loops, nothing for relocalisation). Throws Error (kResourceExhausted)
  // when `excluded` is larger than the limit.
  SharingKeyFrames FindSharing(const BowVector& query,
                               const std::unordered_set<KeyFrameId>& excluded) const;

 private:
  struct Slot {
    KeyFrameId id = 0;
    BowVector bow;
    bool used = false;
  };
  ScoringType scoring_;
  KeyFrameDatabaseLimits limits_;
  std::vector<Slot> slots_;
  std::vector<std::uint32_t> free_slots_;
  std::unordered_map<KeyFrameId, std::uint32_t> slot_of_;
  // Word -> slots holding it, in order of addition.
  std::unordered_map<WordId, std::vector<std::uint32_t>> inverted_;
  std::size_t postings_ = 0;
};

// Up to 10 best covisible keyframes of a keyframe, best first
// (ORB-SLAM's KeyFrame::GetBestCovisibilityKeyFrames(10)).
using BestCovisibles = std::function<std::vector<KeyFrameId>(KeyFrameId)>;

// The number of covisible keyframes each candidate accumulates over.
inline constexpr std::size_t kCovisiblesAccumulated = 10;

// Steps 3 and 4 of loop candidates: every scored keyframe with score >=
// min_score accumulates its score and those of its best covisible keyframes
// that are in `sharing.scored`; its group is represented by the best-scoring
// of them; groups above 0.75 x the best accumulated score (starting at
// min_score) are kept, each representative once, in order. Only the first
// kCovisiblesAccumulated ids `covisibles` gives are used.
std::vector<KeyFrameId> SelectLoopCandidates(const SharingKeyFrames& sharing, float min_score,
                                             const BestCovisibles& covisibles);

// The same for relocalisation: no min_score (the best accumulated score
// starts at 0).
std::vector<KeyFrameId> SelectRelocalizationCandidates(const SharingKeyFrames& sharing,
                                                       const BestCovisibles& covisibles);

}  // namespace hbrb::keyframes
