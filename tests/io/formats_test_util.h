// Helpers shared by the format tests.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb::testing {

inline VocabularyPtr Build(const TreeSpec& spec) { return Vocabulary::FromSpec(spec, "spec"); }

inline std::vector<std::uint8_t> ToBytes(const std::string& text) {
  return std::vector<std::uint8_t>(text.begin(), text.end());
}

// `spec` with internal weights 0 and leaf weights rounded to what `format`
// keeps: binary32 for ORB-SLAM binary and FBoW, exact for the others.
inline TreeSpec RoundWeightsFor(TreeSpec spec, VocabularyFormat format) {
  for (NodeRecord& node : spec.nodes) {
    if (!node.is_leaf) {
      node.weight = 0;
    } else if (format == VocabularyFormat::kOrbSlamBinary || format == VocabularyFormat::kFbow) {
      node.weight = static_cast<float>(node.weight);
    }
  }
  return spec;
}

// True when the FBoW writer can hold the tree unchanged: L1, TF-IDF and a
// leaf at depth L.
inline bool FbowCanHold(const TreeSpec& spec) {
  if (spec.scoring != ScoringType::kL1 || spec.weighting != WeightingType::kTfIdf) return false;
  std::vector<int> depth(spec.nodes.size() + 1, 0);
  int deepest = 0;
  // Parents may follow children in spec order: repeat until stable.
  for (bool changed = true; changed;) {
    changed = false;
    for (const NodeRecord& node : spec.nodes) {
      const int d = depth[node.parent] + 1;
      if (depth[node.id] != d) {
        depth[node.id] = d;
        changed = true;
      }
      deepest = std::max(deepest, d);
    }
  }
  return deepest == spec.L;
}

// Same words, feature vectors and values for random descriptors.
inline void ExpectSameTransforms(const Vocabulary& a, const Vocabulary& b, std::uint32_t seed,
                                 double tolerance = 0) {
  for (int image = 0; image < 4; ++image) {
    std::vector<std::uint8_t> descriptors = RandomDescriptors(300, seed + image);
    BowVector bow_a, bow_b;
    FeatureVector fv_a, fv_b;
    a.Transform(descriptors.data(), 300, &bow_a, &fv_a, 1);
    b.Transform(descriptors.data(), 300, &bow_b, &fv_b, 1);
    ASSERT_EQ(bow_a.size(), bow_b.size());
    for (std::size_t i = 0; i < bow_a.size(); ++i) {
      ASSERT_EQ(bow_a[i].word, bow_b[i].word);
      if (tolerance == 0) {
        ASSERT_EQ(bow_a[i].value, bow_b[i].value);
      } else {
        ASSERT_NEAR(bow_a[i].value, bow_b[i].value, tolerance * std::abs(bow_a[i].value));
      }
    }
    EXPECT_EQ(fv_a, fv_b);
  }
}

// Parses `bytes` as a whole file and builds the tree; any failure must be an
// hbrb::Error. Returns the tree or null after an Error.
inline VocabularyPtr ParseOrNull(const std::vector<std::uint8_t>& bytes, const char* what) {
  try {
    LoadedVocabulary loaded = ParseVocabulary(bytes.data(), bytes.size(), what);
    EXPECT_NE(loaded.vocabulary, nullptr);
    return loaded.vocabulary;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos)
        << "error does not name the source: " << e.what();
    return nullptr;
  }
}

}  // namespace hbrb::testing
