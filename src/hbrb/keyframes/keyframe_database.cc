#include "hbrb/keyframes/keyframe_database.h"

#include <algorithm>
#include <string>
#include <utility>

#include "hbrb/core/scoring.h"
#include "hbrb/util/error.h"

namespace hbrb::keyframes {

void KeyFrameDatabaseLimits::Check() const {
  const auto require = [](std::size_t value, const char* name) {
    if (value == 0) {
      throw Error(ErrorCode::kInvalidArgument,
                  std::string("keyframe database limit ") + name + " must be at least 1");
    }
  };
  require(max_keyframes, "max_keyframes");
  require(max_words_per_keyframe, "max_words_per_keyframe");
  require(max_postings, "max_postings");
  require(max_excluded, "max_excluded");
}

KeyFrameDatabase::KeyFrameDatabase(ScoringType scoring, KeyFrameDatabaseLimits limits)
    : scoring_(scoring), limits_(limits) {
  limits_.Check();
}

void KeyFrameDatabase::Add(KeyFrameId id, BowVector bow) {
  const std::string what = "keyframe " + std::to_string(id);
  if (slot_of_.count(id) != 0) throw Error(ErrorCode::kAlreadyExists, what + " is already held");
  if (bow.size() > limits_.max_words_per_keyframe) {
    throw Error(ErrorCode::kResourceExhausted, what + ": " + std::to_string(bow.size()) +
                                                   " words, more than the limit of " +
                                                   std::to_string(limits_.max_words_per_keyframe));
  }
  for (std::size_t i = 1; i < bow.size(); ++i) {
    if (bow[i].word <= bow[i - 1].word) {
      throw Error(ErrorCode::kInvalidArgument,
                  what + ": word ids not strictly increasing at index " + std::to_string(i));
    }
  }
  if (slot_of_.size() >= limits_.max_keyframes) {
    throw Error(ErrorCode::kResourceExhausted, what + ": the database holds its limit of " +
                                                   std::to_string(limits_.max_keyframes) +
                                                   " keyframes");
  }
  if (bow.size() > limits_.max_postings - postings_) {
    throw Error(ErrorCode::kResourceExhausted, what + ": its " + std::to_string(bow.size()) +
                                                   " words would pass the database's limit of " +
                                                   std::to_string(limits_.max_postings) +
                                                   " words held");
  }
  std::uint32_t slot;
  if (!free_slots_.empty()) {
    slot = free_slots_.back();
    free_slots_.pop_back();
  } else {
    slot = static_cast<std::uint32_t>(slots_.size());
    slots_.emplace_back();
  }
  for (const BowEntry& entry : bow) inverted_[entry.word].push_back(slot);
  postings_ += bow.size();
  slots_[slot] = Slot{id, std::move(bow), true};
  slot_of_.emplace(id, slot);
}

void KeyFrameDatabase::Erase(KeyFrameId id) {
  auto it = slot_of_.find(id);
  if (it == slot_of_.end()) {
    throw Error(ErrorCode::kNotFound, "keyframe " + std::to_string(id) + " is not held");
  }
  const std::uint32_t slot = it->second;
  Slot& held = slots_[slot];
  for (const BowEntry& entry : held.bow) {
    auto list = inverted_.find(entry.word);
    std::vector<std::uint32_t>& slots = list->second;
    slots.erase(std::find(slots.begin(), slots.end(), slot));
    if (slots.empty()) inverted_.erase(list);
  }
  postings_ -= held.bow.size();
  held = Slot{};
  free_slots_.push_back(slot);
  slot_of_.erase(it);
}

void KeyFrameDatabase::Clear() {
  slots_.clear();
  free_slots_.clear();
  slot_of_.clear();
  inverted_.clear();
  postings_ = 0;
}

const BowVector* KeyFrameDatabase::Find(KeyFrameId id) const {
  auto it = slot_of_.find(id);
  return it == slot_of_.end() ? nullptr : &slots_[it->second].bow;
}

SharingKeyFrames KeyFrameDatabase::FindSharing(
    const BowVector& query, const std::unordered_set<KeyFrameId>& excluded) const {
  if (excluded.size() > limits_.max_excluded) {
    throw Error(ErrorCode::kResourceExhausted, std::to_string(excluded.size()) +
                                                   " excluded keyframes, more than the limit of " +
                                                   std::to_string(limits_.max_excluded));
  }
  // Step 1: count shared words per keyframe, in order of first sharing.
  std::vector<std::uint32_t> count(slots_.size(), 0);
  std::vector<char> skip(slots_.size(), 0);
  if (!excluded.empty()) {
    for (KeyFrameId id : excluded) {
      auto it = slot_of_.find(id);
      if (it != slot_of_.end()) skip[it->second] = 1;
    }
  }
  std::vector<std::uint32_t> order;
  for (const BowEntry& entry : query) {
    auto list = inverted_.find(entry.word);
    if (list == inverted_.end()) continue;
    for (std::uint32_t slot : list->second) {
      if (skip[slot]) continue;
      if (count[slot]++ == 0) order.push_back(slot);
    }
  }
  SharingKeyFrames result;
  for (std::uint32_t slot : order)
    result.max_common_words = std::max(result.max_common_words, count[slot]);
  // Step 2: ORB-SLAM's int minCommonWords = maxCommonWords * 0.8f.
  result.min_common_words =
      static_cast<std::uint32_t>(static_cast<float>(result.max_common_words) * 0.8f);
  for (std::uint32_t slot : order) {
    if (count[slot] <= result.min_common_words) continue;
    const float score = static_cast<float>(Score(query, slots_[slot].bow, scoring_));
    result.scored.push_back(ScoredKeyFrame{slots_[slot].id, count[slot], score});
  }
  return result;
}

namespace {

// Steps 3 and 4 with the loop's or relocalisation's starting best score.
std::vector<KeyFrameId> SelectCandidates(const SharingKeyFrames& sharing, bool apply_min_score,
                                         float min_score, const BestCovisibles& covisibles) {
  std::unordered_map<KeyFrameId, float> scored;
  scored.reserve(sharing.scored.size());
  for (const ScoredKeyFrame& keyframe : sharing.scored) scored.emplace(keyframe.id, keyframe.score);

  std::vector<std::pair<float, KeyFrameId>> groups;
  float best_accumulated = apply_min_score ? min_score : 0.0f;
  for (const ScoredKeyFrame& keyframe : sharing.scored) {
    if (apply_min_score && !(keyframe.score >= min_score)) continue;
    float best = keyframe.score;
    float accumulated = keyframe.score;
    KeyFrameId representative = keyframe.id;
    const std::vector<KeyFrameId> neighbours =
        covisibles ? covisibles(keyframe.id) : std::vector<KeyFrameId>{};
    const std::size_t n = std::min(neighbours.size(), kCovisiblesAccumulated);
    for (std::size_t i = 0; i < n; ++i) {
      auto it = scored.find(neighbours[i]);
      if (it == scored.end()) continue;
      accumulated += it->second;
      if (it->second > best) {
        best = it->second;
        representative = it->first;
      }
    }
    groups.emplace_back(accumulated, representative);
    if (accumulated > best_accumulated) best_accumulated = accumulated;
  }
  const float retain_above = 0.75f * best_accumulated;
  std::vector<KeyFrameId> candidates;
  std::unordered_set<KeyFrameId> added;
  for (const auto& [accumulated, representative] : groups) {
    if (accumulated > retain_above && added.insert(representative).second) {
      candidates.push_back(representative);
    }
  }
  return candidates;
}

}  // namespace

std::vector<KeyFrameId> SelectLoopCandidates(const SharingKeyFrames& sharing, float min_score,
                                             const BestCovisibles& covisibles) {
  return SelectCandidates(sharing, true, min_score, covisibles);
}

std::vector<KeyFrameId> SelectRelocalizationCandidates(const SharingKeyFrames& sharing,
                                                       const BestCovisibles& covisibles) {
  return SelectCandidates(sharing, false, 0.0f, covisibles);
}

}  // namespace hbrb::keyframes
