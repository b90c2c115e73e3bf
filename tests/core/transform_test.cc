#include <gtest/gtest.h>

#include <algorithm>
#include <ostream>
#include <random>
#include <tuple>

#include "hbrb/core/kernels.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/sort_keys.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/util/error.h"
#include "oracle.h"
#include "test_support.h"

namespace hbrb {
namespace {

using testing::OracleTree;
using testing::RandomDescriptors;
using testing::RandomTreeSpec;

// Descriptors near the tree's own node descriptors (a few bits flipped), so
// that descents are not all alike and ties occur.
std::vector<std::uint8_t> DescriptorsNearNodes(const TreeSpec& spec, std::size_t n,
                                               std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint8_t> out(n * kDescriptorBytes);
  for (std::size_t i = 0; i < n; ++i) {
    const Descriptor& base = spec.nodes[rng() % spec.nodes.size()].descriptor;
    std::copy(base.begin(), base.end(), out.begin() + i * kDescriptorBytes);
    const int flips = static_cast<int>(rng() % 40);
    for (int f = 0; f < flips; ++f) {
      const unsigned bit = rng() % 256;
      out[i * kDescriptorBytes + bit / 8] ^= static_cast<std::uint8_t>(1u << (bit % 8));
    }
  }
  return out;
}

struct Shape {
  int k;
  int L;
  bool ragged;
  int min_children;
};

// How test names and failures show a shape: "k10_L3_full_min10" (the default
// would print its bytes, padding included).
void PrintTo(const Shape& shape, std::ostream* out) {
  *out << "k" << shape.k << "_L" << shape.L << (shape.ragged ? "_ragged" : "_full") << "_min"
       << shape.min_children;
}

class TransformOracleTest : public ::testing::TestWithParam<std::tuple<Shape, int>> {};

TEST_P(TransformOracleTest, MatchesBruteForceOracleAtEverySimdLevel) {
  const auto [shape, weighting_index] = GetParam();
  const auto weighting = static_cast<WeightingType>(weighting_index);
  for (int scoring_index = 0; scoring_index < 6; ++scoring_index) {
    const auto scoring = static_cast<ScoringType>(scoring_index);
    const std::uint32_t seed = 1000u * shape.k + 10u * shape.L + scoring_index;
    const TreeSpec spec = RandomTreeSpec(shape.k, shape.L, seed, shape.ragged, shape.min_children,
                                         0.15, scoring, weighting);
    const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "random tree");
    const OracleTree oracle(spec);
    std::vector<std::uint8_t> descriptors = DescriptorsNearNodes(spec, 300, seed + 1);
    const std::vector<std::uint8_t> random = RandomDescriptors(200, seed + 2);
    descriptors.insert(descriptors.end(), random.begin(), random.end());
    for (int levelsup : {0, 1, 2, shape.L, shape.L + 3}) {
      BowVector expected_bow;
      FeatureVector expected_fv;
      oracle.Transform(descriptors, levelsup, &expected_bow, &expected_fv);
      for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
        if (!CpuSupports(level)) continue;
        SCOPED_TRACE(::testing::Message()
                     << "k=" << shape.k << " L=" << shape.L << " scoring=" << ScoringName(scoring)
                     << " levelsup=" << levelsup << " simd=" << SimdLevelName(level));
        BowVector bow;
        FeatureVector fv;
        vocabulary->Transform(descriptors.data(), descriptors.size() / kDescriptorBytes, &bow, &fv,
                              levelsup, level);
        ASSERT_EQ(bow, expected_bow);
        ASSERT_EQ(fv, expected_fv);
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, TransformOracleTest,
    ::testing::Combine(::testing::Values(Shape{10, 3, false, 10}, Shape{10, 4, true, 1},
                                         Shape{3, 6, true, 2}, Shape{2, 1, false, 1},
                                         Shape{17, 2, true, 1}),
                       ::testing::Values(0, 1, 2, 3)));

TEST(QuantizeTest, EverySimdLevelEqualsScalarOnManyDescriptors) {
  const TreeSpec spec = RandomTreeSpec(10, 5, 77, /*ragged=*/true, 1);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "random tree");
  const std::vector<std::uint8_t> descriptors = DescriptorsNearNodes(spec, 5000, 78);
  const std::size_t n = descriptors.size() / kDescriptorBytes;
  std::vector<WordId> scalar_words(n), words(n);
  std::vector<NodeId> scalar_nodes(n), nodes(n);
  vocabulary->Quantize(descriptors.data(), n, scalar_words.data(), scalar_nodes.data(), 2,
                       SimdLevel::kScalar);
  for (SimdLevel level : {SimdLevel::kAvx2, SimdLevel::kAvx512, SimdLevel::kBest}) {
    if (!CpuSupports(level)) continue;
    vocabulary->Quantize(descriptors.data(), n, words.data(), nodes.data(), 2, level);
    EXPECT_EQ(words, scalar_words) << SimdLevelName(level);
    EXPECT_EQ(nodes, scalar_nodes) << SimdLevelName(level);
  }
}

// The descent records and the sections give the brute-force oracle's words
// and FeatureVector nodes at every SIMD level, on trees whose blocks take one
// table line (k = 10), a record of odd children (k = 17, 3) and tables of
// many lines (k = 255).
TEST(QuantizeTest, RecordsAndSectionsEqualTheOracleAtEverySimdLevel) {
  for (const Shape shape : {Shape{10, 5, true, 1}, Shape{17, 3, true, 1}, Shape{3, 6, true, 2},
                            Shape{255, 2, true, 1}}) {
    const TreeSpec spec =
        RandomTreeSpec(shape.k, shape.L, 31u * shape.k + shape.L, shape.ragged, shape.min_children);
    const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "random tree");
    const OracleTree oracle(spec);
    std::vector<std::uint8_t> descriptors = DescriptorsNearNodes(spec, 700, shape.k);
    const std::vector<std::uint8_t> random = RandomDescriptors(100, shape.k + 1);
    descriptors.insert(descriptors.end(), random.begin(), random.end());
    const std::size_t n = descriptors.size() / kDescriptorBytes;
    for (int levelsup : {0, 1, shape.L - 1, shape.L + 2}) {
      std::vector<WordId> expected_words(n);
      std::vector<NodeId> expected_nodes(n);
      for (std::size_t i = 0; i < n; ++i) {
        oracle.Descend(descriptors.data() + i * kDescriptorBytes, std::min(levelsup, shape.L),
                       &expected_words[i], &expected_nodes[i]);
      }
      for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
        if (!CpuSupports(level)) continue;
        SCOPED_TRACE(::testing::Message() << "k=" << shape.k << " L=" << shape.L << " levelsup="
                                          << levelsup << " simd=" << SimdLevelName(level));
        std::vector<WordId> words(n), section_words(n), bow_only_words(n);
        std::vector<NodeId> nodes(n), section_nodes(n);
        vocabulary->Quantize(descriptors.data(), n, words.data(), nodes.data(), levelsup, level);
        vocabulary->Quantize(descriptors.data(), n, section_words.data(), section_nodes.data(),
                             levelsup, level, Descent::kSections);
        // Without nodes asked for, the records take a descent of their own.
        vocabulary->Quantize(descriptors.data(), n, bow_only_words.data(), nullptr, levelsup,
                             level);
        EXPECT_EQ(words, expected_words);
        EXPECT_EQ(nodes, expected_nodes);
        EXPECT_EQ(section_words, expected_words);
        EXPECT_EQ(section_nodes, expected_nodes);
        EXPECT_EQ(bow_only_words, expected_words);
      }
    }
  }
}

// Each level's nearest-child kernel, and the baseline's, against the scalar
// one for every count from 1 to 40 (the packed AVX-512 path ends at 16), with
// children repeated so that ties are common.
TEST(KernelTest, EveryNearestKernelEqualsScalarForEveryCount) {
  std::mt19937 rng(41);
  const std::vector<std::uint8_t> pool = RandomDescriptors(6, 42);
  for (std::uint32_t count = 1; count <= 40; ++count) {
    for (int trial = 0; trial < 200; ++trial) {
      std::vector<std::uint8_t> children(count * kDescriptorBytes);
      for (std::uint32_t c = 0; c < count; ++c) {
        std::copy_n(pool.begin() + (rng() % 6) * kDescriptorBytes, kDescriptorBytes,
                    children.begin() + c * kDescriptorBytes);
        if (rng() % 2) children[c * kDescriptorBytes + rng() % 32] ^= 1u << (rng() % 8);
      }
      const std::vector<std::uint8_t> query = RandomDescriptors(1, rng());
      const std::uint32_t expected = kernels::NearestScalar(query.data(), children.data(), count);
      SCOPED_TRACE(::testing::Message() << "count=" << count << " trial=" << trial);
      if (CpuSupports(SimdLevel::kAvx2)) {
        ASSERT_EQ(kernels::NearestAvx2(query.data(), children.data(), count), expected);
        ASSERT_EQ(kernels::NearestAvx2ByChild(query.data(), children.data(), count), expected);
      }
      if (CpuSupports(SimdLevel::kAvx512)) {
        ASSERT_EQ(kernels::NearestAvx512(query.data(), children.data(), count), expected);
        ASSERT_EQ(kernels::NearestAvx512ByPairs(query.data(), children.data(), count), expected);
      }
    }
  }
}

TEST(QuantizeTest, BatchedEqualsOneByOne) {
  const TreeSpec spec = RandomTreeSpec(8, 4, 5, /*ragged=*/true, 1);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "random tree");
  const std::vector<std::uint8_t> descriptors = DescriptorsNearNodes(spec, 999, 6);
  const std::size_t n = descriptors.size() / kDescriptorBytes;
  std::vector<WordId> batch(n);
  std::vector<NodeId> batch_nodes(n);
  vocabulary->Quantize(descriptors.data(), n, batch.data(), batch_nodes.data(), 1);
  for (std::size_t i = 0; i < n; ++i) {
    WordId word;
    NodeId node;
    vocabulary->Quantize(descriptors.data() + i * kDescriptorBytes, 1, &word, &node, 1);
    ASSERT_EQ(word, batch[i]) << "descriptor " << i;
    ASSERT_EQ(node, batch_nodes[i]) << "descriptor " << i;
  }
}

TEST(TransformTest, TiesGoToTheFirstSibling) {
  TreeSpec spec;
  spec.k = 3;
  spec.L = 1;
  for (NodeId id = 1; id <= 3; ++id) {
    NodeRecord node;
    node.id = id;
    node.is_leaf = true;
    node.weight = 1.0;
    spec.nodes.push_back(node);
  }
  spec.nodes[0].descriptor[0] = 0x01;
  spec.nodes[1].descriptor[0] = 0x02;
  spec.nodes[2].descriptor[0] = 0x07;
  AssignWordIdsInFileOrder(&spec);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "three leaves");
  Descriptor query{};
  query[0] = 0x03;  // At distance 1 from all three children.
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    WordId word = 99;
    vocabulary->Quantize(query.data(), 1, &word, nullptr, 0, level);
    EXPECT_EQ(word, 0u) << SimdLevelName(level);
  }
  // Swapping the sibling order moves the tie.
  std::swap(spec.nodes[0].descriptor, spec.nodes[1].descriptor);
  const VocabularyPtr swapped = Vocabulary::FromSpec(spec, "three leaves swapped");
  WordId word = 99;
  swapped->Quantize(query.data(), 1, &word);
  EXPECT_EQ(word, 0u);
  query[0] = 0x01;
  swapped->Quantize(query.data(), 1, &word);
  EXPECT_EQ(word, 1u);
}

TEST(TransformTest, WordsOfWeightZeroVanishFromBothVectors) {
  TreeSpec spec = RandomTreeSpec(4, 2, 9, false, 4, 0.0);
  spec.weighting = WeightingType::kTf;
  const VocabularyPtr full = Vocabulary::FromSpec(spec, "tree");
  const std::vector<std::uint8_t> descriptors = RandomDescriptors(400, 10);
  std::vector<WordId> words(400);
  full->Quantize(descriptors.data(), 400, words.data());
  const WordId dead = words[0];
  for (NodeRecord& node : spec.nodes) {
    if (node.is_leaf && node.word == dead) node.weight = 0;
  }
  const VocabularyPtr with_dead = Vocabulary::FromSpec(spec, "tree");
  BowVector bow;
  FeatureVector fv;
  with_dead->Transform(descriptors.data(), 400, &bow, &fv, 1);
  for (const BowEntry& e : bow) EXPECT_NE(e.word, dead);
  std::size_t features = 0;
  for (const FeatureNode& node : fv) {
    for (std::uint32_t f : node.features) EXPECT_NE(words[f], dead);
    features += node.features.size();
  }
  EXPECT_EQ(features, static_cast<std::size_t>(std::count_if(words.begin(), words.end(),
                                                             [&](WordId w) { return w != dead; })));
}

TEST(TransformTest, EmptyInputGivesEmptyVectors) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(RandomTreeSpec(5, 3, 1), "tree");
  BowVector bow{{1, 2.0}};
  FeatureVector fv{{1, {2}}};
  vocabulary->Transform(nullptr, 0, &bow, &fv, 2);
  EXPECT_TRUE(bow.empty());
  EXPECT_TRUE(fv.empty());
}

// The radix sort equals a stable sort by the high halves for every width of
// high part (one, two and three passes, and the pass skipped when every key
// has the same digit), below and above the size where it hands over to
// std::sort.
TEST(SortKeysTest, EqualsAStableSortByTheHighHalfForEveryWidth) {
  std::mt19937 rng(5);
  for (int bits = 0; bits <= 32; ++bits) {
    const std::uint32_t max_high = bits == 0 ? 0 : 0xFFFFFFFFu >> (32 - bits);
    for (std::size_t n : {0, 1, 63, 64, 1000, 5000}) {
      for (int pattern = 0; pattern < 3; ++pattern) {
        std::vector<std::uint64_t> keys(n);
        for (std::size_t i = 0; i < n; ++i) {
          // 0: any high; 1: one high for all (every pass skipped); 2: highs
          // that differ in the top bit only (the lower passes skipped).
          std::uint32_t high = static_cast<std::uint32_t>(rng()) & max_high;
          if (pattern == 1) high = max_high;
          if (pattern == 2) high = bits == 0 || rng() % 2 == 0 ? 0 : std::uint32_t{1} << (bits - 1);
          keys[i] = (std::uint64_t{high} << 32) | i;
        }
        std::vector<std::uint64_t> expected = keys;
        std::stable_sort(expected.begin(), expected.end(),
                         [](std::uint64_t a, std::uint64_t b) { return (a >> 32) < (b >> 32); });
        std::vector<std::uint64_t> scratch;
        SortKeys(max_high, &keys, &scratch);
        ASSERT_EQ(keys, expected) << "bits=" << bits << " n=" << n << " pattern=" << pattern;
      }
    }
  }
}

// A FeatureVector that held another image's nodes, more or fewer of them,
// comes out as a fresh one would.
TEST(TransformTest, AReusedFeatureVectorEqualsAFreshOne) {
  const TreeSpec spec = RandomTreeSpec(10, 4, 12, /*ragged=*/true, 1);
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "tree");
  BowVector reused_bow;
  FeatureVector reused_fv;
  for (std::size_t n : {900, 40, 2000, 0, 300}) {
    const std::vector<std::uint8_t> descriptors = DescriptorsNearNodes(spec, n, 13 + n);
    BowVector bow;
    FeatureVector fv;
    vocabulary->Transform(descriptors.data(), n, &bow, &fv, 1);
    vocabulary->Transform(descriptors.data(), n, &reused_bow, &reused_fv, 1);
    EXPECT_EQ(reused_bow, bow) << n;
    EXPECT_EQ(reused_fv, fv) << n;
  }
}

// A count past what 32-bit feature numbers hold is refused before any
// descriptor is read or any memory is taken.
TEST(TransformTest, MoreDescriptorsThanFeatureNumbersAreRefused) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(RandomTreeSpec(5, 3, 1), "tree");
  const std::size_t too_many = std::size_t{1} << 32;
  BowVector bow;
  FeatureVector fv;
  try {
    vocabulary->Transform(nullptr, too_many, &bow, &fv, 2);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("4294967296 descriptors"), std::string::npos) << e.what();
  }
  EXPECT_THROW(BuildBowVector(*vocabulary, nullptr, too_many, &bow), Error);
}

TEST(TransformTest, NormalisedVectorsHaveUnitNorm) {
  for (ScoringType scoring : {ScoringType::kL1, ScoringType::kL2, ScoringType::kChiSquare}) {
    const VocabularyPtr vocabulary = Vocabulary::FromSpec(
        RandomTreeSpec(10, 3, 3, false, 10, 0.0, scoring, WeightingType::kTfIdf), "tree");
    const std::vector<std::uint8_t> descriptors = RandomDescriptors(500, 4);
    BowVector bow;
    vocabulary->Transform(descriptors.data(), 500, &bow);
    double l1 = 0, l2 = 0;
    for (const BowEntry& e : bow) {
      l1 += e.value;
      l2 += e.value * e.value;
    }
    EXPECT_NEAR(scoring == ScoringType::kL2 ? l2 : l1, 1.0, 1e-12);
  }
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

TEST(TransformBatchTest, EqualsOneTransformPerImage) {
  const VocabularyPtr vocabulary =
      Vocabulary::FromSpec(testing::RandomTreeSpec(6, 4, 21, true, 1), "tree");
  std::vector<std::vector<std::uint8_t>> images;
  std::vector<Vocabulary::DescriptorSpan> spans;
  for (std::uint32_t i = 0; i < 7; ++i) {
    images.push_back(testing::RandomDescriptors(i * 37, 30 + i));
  }
  for (const auto& image : images) spans.push_back({image.data(), image.size() / kDescriptorBytes});
  std::vector<BowVector> bows;
  std::vector<FeatureVector> fvs;
  vocabulary->TransformBatch(spans, &bows, &fvs, 2);
  ASSERT_EQ(bows.size(), images.size());
  for (std::size_t i = 0; i < images.size(); ++i) {
    BowVector bow;
    FeatureVector fv;
    vocabulary->Transform(images[i].data(), spans[i].count, &bow, &fv, 2);
    EXPECT_EQ(bows[i], bow) << i;
    EXPECT_EQ(fvs[i], fv) << i;
  }
}

}  // namespace
}  // namespace hbrb
