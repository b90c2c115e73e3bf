#include "hbrb/core/vocabulary.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <thread>

#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

using testing::RandomTreeSpec;

using testing::ExpectSameSpec;

TEST(VocabularyTest, ToSpecGivesBackTheSpec) {
  const TreeSpec spec = RandomTreeSpec(10, 4, 1, /*ragged=*/true, 1);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "spec");
  ExpectSameSpec(spec, vocabulary->ToSpec());
  EXPECT_EQ(vocabulary->num_nodes(), spec.nodes.size() + 1);
}

TEST(VocabularyTest, NodesMayComeInAnyOrderWithSiblingOrderKept) {
  TreeSpec spec = RandomTreeSpec(4, 3, 2, false, 2);
  // Reverse the listing but keep every parent's children in their order.
  TreeSpec shuffled = spec;
  std::stable_sort(shuffled.nodes.begin(), shuffled.nodes.end(),
                   [](const NodeRecord& a, const NodeRecord& b) { return a.parent > b.parent; });
  const VocabularyPtr a = Vocabulary::FromSpec(spec, "a");
  const VocabularyPtr b = Vocabulary::FromSpec(shuffled, "b");
  EXPECT_EQ(a->checksum(), b->checksum());
}

TEST(VocabularyTest, StatsCountNodesWordsAndDeadWords) {
  const TreeSpec spec = RandomTreeSpec(5, 3, 4, true, 1, 0.3);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "spec");
  const TreeStats stats = vocabulary->Stats();
  std::size_t nodes = 0, words = 0, dead = 0;
  for (std::size_t d = 0; d < stats.nodes_at_depth.size(); ++d) {
    nodes += stats.nodes_at_depth[d];
    words += stats.words_at_depth[d];
  }
  for (const NodeRecord& node : spec.nodes) dead += node.is_leaf && node.weight == 0;
  EXPECT_EQ(nodes, spec.nodes.size() + 1);
  EXPECT_EQ(words, vocabulary->num_words());
  EXPECT_EQ(stats.dead_words, dead);
  EXPECT_GT(dead, 0u);
}

// Expects FromSpec to reject `spec` with a kCorrupt error whose message
// contains `fragment`.
void ExpectRejected(const TreeSpec& spec, const std::string& fragment) {
  try {
    Vocabulary::FromSpec(spec, "test.txt");
    FAIL() << "accepted a tree that should fail with '" << fragment << "'";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
    EXPECT_NE(std::string(e.what()).find("test.txt"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(VocabularyTest, RejectsInvalidTrees) {
  const TreeSpec good = RandomTreeSpec(3, 3, 5, false, 2);
  TreeSpec spec = good;
  spec.nodes.clear();
  ExpectRejected(spec, "no nodes");

  spec = good;
  spec.nodes[3].id = spec.nodes[2].id;
  ExpectRejected(spec, "duplicate id");

  spec = good;
  spec.nodes.back().id = 100000;
  ExpectRejected(spec, "ids must be");

  spec = good;
  spec.nodes[1].parent = 99999;
  ExpectRejected(spec, "does not exist");

  spec = good;
  for (NodeRecord& node : spec.nodes) {
    if (!node.is_leaf) {
      node.is_leaf = true;
      break;
    }
  }
  ExpectRejected(spec, "leaf with children");

  spec = good;
  for (NodeRecord& node : spec.nodes) {
    if (node.is_leaf) {
      node.is_leaf = false;
      break;
    }
  }
  ExpectRejected(spec, "without children");

  spec = good;
  for (NodeRecord& node : spec.nodes) {
    if (node.is_leaf) node.word = 0;
  }
  ExpectRejected(spec, "repeated");

  spec = good;
  spec.nodes.back().word = 5000;
  ExpectRejected(spec, "out of range");

  spec = good;
  spec.L = 2;
  ExpectRejected(spec, "deeper than L");

  spec = good;
  spec.nodes.back().weight = -1;
  ExpectRejected(spec, "weight");

  spec = good;
  spec.nodes.back().weight = std::nan("");
  ExpectRejected(spec, "weight");

  // Two internal nodes that are each other's parent, detached from the root.
  spec = good;
  NodeId first_internal = 0;
  for (NodeRecord& node : spec.nodes) {
    if (!node.is_leaf && node.parent != 0) {
      first_internal = node.id;
      break;
    }
  }
  ASSERT_NE(first_internal, 0u);
  const NodeId parent = spec.nodes[first_internal - 1].parent;
  spec.nodes[parent - 1].parent = first_internal;
  ExpectRejected(spec, "not reachable");

  spec = good;
  spec.scoring = static_cast<ScoringType>(7);
  ExpectRejected(spec, "scoring");

  // No node has more children than any tree's k may be (kMaxBranching); 255
  // are a tree, 256 are not.
  for (int children : {255, 256}) {
    spec = TreeSpec{};
    spec.k = 255;
    spec.L = 1;
    for (int c = 0; c < children; ++c) {
      NodeRecord leaf;
      leaf.id = static_cast<NodeId>(c + 1);
      leaf.is_leaf = true;
      leaf.word = static_cast<WordId>(c);
      leaf.weight = 1;
      leaf.descriptor[c % 32] = static_cast<std::uint8_t>(1u << (c / 32));
      spec.nodes.push_back(leaf);
    }
    if (children == 255) {
      EXPECT_EQ(Vocabulary::FromSpec(spec, "test.txt")->num_words(), 255u);
    } else {
      ExpectRejected(spec, "256 children, beyond the limit of 255");
    }
  }
}

TEST(VocabularyTest, SharedAcrossThreadsWithoutLocks) {
  const TreeSpec spec = RandomTreeSpec(10, 4, 8, false, 5);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "spec");
  const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(2000, 9);
  BowVector expected;
  vocabulary->Transform(descriptors.data(), 2000, &expected);
  std::vector<std::thread> threads;
  std::atomic<int> mismatches{0};
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&] {
      for (int r = 0; r < 20; ++r) {
        BowVector bow;
        vocabulary->Transform(descriptors.data(), 2000, &bow);
        if (bow != expected) ++mismatches;
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(mismatches.load(), 0);
}

}  // namespace
}  // namespace hbrb
