// A brute-force reference of DBoW2's descent and transform, written straight
// from the definitions over a TreeSpec, for checking the flat tree.
#pragma once

#include <cmath>
#include <map>
#include <vector>

#include "hbrb/core/scoring.h"
#include "hbrb/core/types.h"
#include "hbrb/core/vocabulary.h"

namespace hbrb::testing {

class OracleTree {
 public:
  explicit OracleTree(const TreeSpec& spec) : spec_(spec), children_(spec.nodes.size() + 1) {
    by_id_.resize(spec.nodes.size() + 1);
    for (const NodeRecord& node : spec.nodes) {
      children_[node.parent].push_back(node.id);
      by_id_[node.id] = node;
      if (node.is_leaf) {
        if (weights_.size() <= node.word) weights_.resize(node.word + 1, 0.0);
        weights_[node.word] = node.weight;
      }
    }
  }

  // Word and FeatureVector node of one descriptor.
  void Descend(const std::uint8_t* d, int levelsup, WordId* word, NodeId* fv_node) const {
    NodeId current = 0;
    int depth = 0;
    const int fv_depth = spec_.L - levelsup;
    *fv_node = 0;
    while (current == 0 || !by_id_[current].is_leaf) {
      NodeId best = 0;
      int best_distance = 1 << 20;
      for (NodeId child : children_[current]) {
        const int distance = HammingDistance(d, by_id_[child].descriptor.data());
        if (distance < best_distance) {
          best_distance = distance;
          best = child;
        }
      }
      current = best;
      ++depth;
      if (depth == fv_depth) *fv_node = current;
    }
    if (depth < fv_depth) *fv_node = current;
    *word = by_id_[current].word;
  }

  void Transform(const std::vector<std::uint8_t>& descriptors, int levelsup, BowVector* bow,
                 FeatureVector* fv) const {
    const std::size_t n = descriptors.size() / kDescriptorBytes;
    std::map<WordId, double> values;
    std::map<NodeId, std::vector<std::uint32_t>> groups;
    const bool per_feature =
        spec_.weighting == WeightingType::kTf || spec_.weighting == WeightingType::kTfIdf;
    for (std::size_t i = 0; i < n; ++i) {
      WordId word;
      NodeId node;
      Descend(descriptors.data() + i * kDescriptorBytes, levelsup, &word, &node);
      const double weight = weights_[word];
      if (weight <= 0) continue;
      if (per_feature) {
        values[word] += weight;
      } else {
        values.emplace(word, weight);
      }
      groups[node].push_back(static_cast<std::uint32_t>(i));
    }
    bow->clear();
    for (const auto& [word, value] : values) bow->push_back({word, value});
    if (spec_.scoring == ScoringType::kDotProduct) {
      if (per_feature && !bow->empty()) {
        const double distinct = static_cast<double>(bow->size());
        for (BowEntry& e : *bow) e.value /= distinct;
      }
    } else {
      double norm = 0;
      for (const BowEntry& e : *bow) {
        norm += spec_.scoring == ScoringType::kL2 ? e.value * e.value : std::fabs(e.value);
      }
      if (spec_.scoring == ScoringType::kL2) norm = std::sqrt(norm);
      if (norm > 0) {
        for (BowEntry& e : *bow) e.value /= norm;
      }
    }
    fv->clear();
    for (const auto& [node, features] : groups) fv->push_back({node, features});
  }

 private:
  TreeSpec spec_;
  std::vector<std::vector<NodeId>> children_;
  std::vector<NodeRecord> by_id_;
  std::vector<double> weights_;
};

}  // namespace hbrb::testing
