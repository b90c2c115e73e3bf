// A brute-force reference of ORB-SLAM's KeyFrameDatabase queries, written
// from docs/algorithms.md section 5 and independent of src/hbrb/keyframes:
// every keyframe is compared with the query word by word, no inverted file.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <map>
#include <set>
#include <vector>

#include "hbrb/core/scoring.h"
#include "hbrb/core/types.h"

namespace hbrb::testing {

struct OracleKeyFrame {
  std::uint64_t id = 0;
  BowVector bow;
};

// keyframes: in order of addition. covisibles(id): best covisible first.
// loop: exclude `excluded` and apply min_score; else relocalisation.
inline std::vector<std::uint64_t> OracleCandidates(
    const std::vector<OracleKeyFrame>& keyframes, const BowVector& query,
    const std::set<std::uint64_t>& excluded, bool loop, float min_score, ScoringType scoring,
    const std::function<std::vector<std::uint64_t>(std::uint64_t)>& covisibles) {
  // 1. Shared words per keyframe; order: the first query word (increasing id)
  //    a keyframe shares, then order of addition.
  struct Sharing {
    std::size_t first_word_index;
    std::size_t addition_index;
    int count;
    std::uint64_t id;
  };
  std::vector<Sharing> sharing;
  for (std::size_t k = 0; k < keyframes.size(); ++k) {
    if (excluded.count(keyframes[k].id)) continue;
    int count = 0;
    std::size_t first = 0;
    for (std::size_t q = 0; q < query.size(); ++q) {
      const bool shares = std::any_of(keyframes[k].bow.begin(), keyframes[k].bow.end(),
                                      [&](const BowEntry& e) { return e.word == query[q].word; });
      if (shares && count++ == 0) first = q;
    }
    if (count > 0) sharing.push_back({first, k, count, keyframes[k].id});
  }
  std::stable_sort(sharing.begin(), sharing.end(), [](const Sharing& a, const Sharing& b) {
    return a.first_word_index != b.first_word_index ? a.first_word_index < b.first_word_index
                                                    : a.addition_index < b.addition_index;
  });
  if (sharing.empty()) return {};
  // 2. minCommonWords = int(0.8f x max); score those with more.
  int max_common = 0;
  for (const Sharing& s : sharing) max_common = std::max(max_common, s.count);
  const int min_common = static_cast<int>(static_cast<float>(max_common) * 0.8f);
  std::vector<std::pair<std::uint64_t, float>> scored;
  std::map<std::uint64_t, float> score_of;
  for (const Sharing& s : sharing) {
    if (s.count <= min_common) continue;
    const BowVector* bow = nullptr;
    for (const OracleKeyFrame& k : keyframes) {
      if (k.id == s.id) bow = &k.bow;
    }
    const float score = static_cast<float>(Score(query, *bow, scoring));
    scored.emplace_back(s.id, score);
    score_of[s.id] = score;
  }
  // 3. Accumulate over the 10 best covisible keyframes scored in step 2.
  std::vector<std::pair<float, std::uint64_t>> groups;
  float best_accumulated = loop ? min_score : 0.0f;
  for (const auto& [id, score] : scored) {
    if (loop && score < min_score) continue;
    float accumulated = score;
    float best = score;
    std::uint64_t representative = id;
    std::vector<std::uint64_t> neighbours =
        covisibles ? covisibles(id) : std::vector<std::uint64_t>{};
    if (neighbours.size() > 10) neighbours.resize(10);
    for (std::uint64_t n : neighbours) {
      auto it = score_of.find(n);
      if (it == score_of.end()) continue;
      accumulated += it->second;
      if (it->second > best) {
        best = it->second;
        representative = n;
      }
    }
    groups.emplace_back(accumulated, representative);
    best_accumulated = std::max(best_accumulated, accumulated);
  }
  // 4. Groups above 0.75 x the best, each representative once.
  const float retain = 0.75f * best_accumulated;
  std::vector<std::uint64_t> candidates;
  for (const auto& [accumulated, representative] : groups) {
    if (accumulated > retain &&
        std::find(candidates.begin(), candidates.end(), representative) == candidates.end()) {
      candidates.push_back(representative);
    }
  }
  return candidates;
}

}  // namespace hbrb::testing
