// Tests of the vocabulary trainer.
#include "hbrb/train/train.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <map>
#include <random>
#include <set>
#include <vector>

#include "hbrb/features/features.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

constexpr Clusterer kAllClusterers[] = {Clusterer::kHbrb, Clusterer::kKMajority,
                                        Clusterer::kLocalBrb, Clusterer::kConsistent};

void FlipBit(std::uint8_t* d, int bit) {
  d[bit / 8] ^= static_cast<std::uint8_t>(1u << (7 - bit % 8));
}

// `clusters` random centres, `per_cluster` members each with `flips` random
// bits flipped; one image per member. truth[i] is the cluster of member i.
TrainingSet PlantedClusters(int clusters, int per_cluster, int flips, std::uint32_t seed,
                            std::vector<int>* truth) {
  std::vector<std::uint8_t> centres = testing::RandomDescriptors(clusters, seed);
  std::mt19937 rng(seed + 1);
  TrainingSet set;
  for (int i = 0; i < per_cluster; ++i) {
    for (int c = 0; c < clusters; ++c) {
      std::uint8_t d[32];
      std::memcpy(d, centres.data() + c * 32, 32);
      for (int f = 0; f < flips; ++f) FlipBit(d, static_cast<int>(rng() % 256));
      set.AddImage(d, 1);
      if (truth != nullptr) truth->push_back(c);
    }
  }
  return set;
}

TrainingSet RealDescriptors(const std::filesystem::path& folder, std::size_t images) {
  std::vector<std::string> paths = ListImages({folder.string()});
  paths.resize(std::min(paths.size(), images));
  return ExtractTrainingSet(paths, OrbOptions(), 2, nullptr);
}

Descriptor Bits(std::initializer_list<int> set_bits, bool ones = false) {
  Descriptor d{};
  if (ones) d.fill(0xFF);
  for (int b : set_bits) FlipBit(d.data(), b);
  return d;
}

TEST(Majority, TiesFollowDbow2) {
  // Even n: count >= n/2 gives 1 (ties to 1); odd n: count >= (n+1)/2.
  const Descriptor a = Bits({3}), b = Bits({});
  std::vector<std::uint8_t> two(a.begin(), a.end());
  two.insert(two.end(), b.begin(), b.end());
  const Descriptor m2 = MajorityDescriptor(two.data(), 2);
  EXPECT_EQ(m2, a);
  std::vector<std::uint8_t> three = two;
  three.insert(three.end(), b.begin(), b.end());
  EXPECT_EQ(MajorityDescriptor(three.data(), 3), b);
  std::vector<std::uint8_t> three_two = two;
  three_two.insert(three_two.end(), a.begin(), a.end());
  EXPECT_EQ(MajorityDescriptor(three_two.data(), 3), a);
  EXPECT_EQ(MajorityDescriptor(nullptr, 0), Descriptor{});
}

TEST(Binarize, HalfIsOne) {
  std::vector<float> c(256, 0.f);
  c[0] = 0.5f;
  c[9] = 0.49999f;
  c[255] = 1.f;
  const Descriptor d = BinarizeCentroid(c.data());
  EXPECT_EQ(d[0], 0x80);
  EXPECT_EQ(d[1], 0x00);
  EXPECT_EQ(d[31], 0x01);
}

TEST(Train, PlantedClustersRecoveredByEveryClusterer) {
  std::vector<int> truth;
  const TrainingSet set = PlantedClusters(6, 60, 4, 7, &truth);
  for (Clusterer clusterer : kAllClusterers) {
    TrainOptions options;
    options.k = 6;
    options.L = 1;
    options.clusterer = clusterer;
    options.seed = 3;
    const TrainResult result = TrainVocabulary(set, options);
    ASSERT_EQ(result.vocabulary->num_words(), 6u) << ClustererName(clusterer);
    std::vector<WordId> words(set.size());
    result.vocabulary->Quantize(set.descriptors.data(), set.size(), words.data());
    std::map<int, std::set<WordId>> words_of_cluster;
    std::set<WordId> used;
    for (std::size_t i = 0; i < set.size(); ++i) {
      words_of_cluster[truth[i]].insert(words[i]);
      used.insert(words[i]);
    }
    EXPECT_EQ(used.size(), 6u) << ClustererName(clusterer);
    for (const auto& [cluster, ws] : words_of_cluster) {
      EXPECT_EQ(ws.size(), 1u) << ClustererName(clusterer) << " cluster " << cluster;
    }
  }
}

TEST(Train, TinyTreeByHand) {
  // Two tight pairs far apart: {A, B} near zero, {C, D} near all ones.
  const Descriptor a = Bits({}), b = Bits({5}), c = Bits({}, true), d = Bits({200}, true);
  TrainingSet set;
  for (const Descriptor& x : {a, b, c, d}) set.AddImage(x.data(), 1);
  for (Clusterer clusterer : kAllClusterers) {
    TrainOptions options;
    options.k = 2;
    options.L = 2;
    options.clusterer = clusterer;
    const TrainResult result = TrainVocabulary(set, options);
    const TreeSpec spec = result.vocabulary->ToSpec();
    ASSERT_EQ(spec.nodes.size(), 6u) << ClustererName(clusterer);
    // DBoW2 order: 1, 2 children of the root; 3, 4 under 1; 5, 6 under 2.
    const NodeId parents[] = {0, 0, 1, 1, 2, 2};
    std::set<std::string> internal, leaves;
    for (std::size_t i = 0; i < 6; ++i) {
      const NodeRecord& n = spec.nodes[i];
      EXPECT_EQ(n.id, i + 1);
      EXPECT_EQ(n.parent, parents[i]);
      EXPECT_EQ(n.is_leaf, i >= 2);
      const std::string bytes(n.descriptor.begin(), n.descriptor.end());
      (n.is_leaf ? leaves : internal).insert(bytes);
      if (n.is_leaf) {
        EXPECT_EQ(n.word, i - 2);
        EXPECT_NEAR(n.weight, std::log(4.0), 1e-12);  // Each word in one of 4 images.
      }
    }
    // Majorities of the pairs: ties (one differing bit of two) give 1.
    EXPECT_EQ(internal, (std::set<std::string>{std::string(b.begin(), b.end()),
                                               std::string(c.begin(), c.end())}))
        << ClustererName(clusterer);
    EXPECT_EQ(leaves.size(), 4u);
    EXPECT_EQ(result.stats.dead_words, 0u);
    EXPECT_EQ(result.stats.mismatched, 0u);
  }
}

TEST(Train, ByteIdenticalForOneAndTwoThreads) {
  // Large enough for the root to be clustered by both threads together.
  const TrainingSet set = PlantedClusters(64, 700, 30, 11, nullptr);
  for (Clusterer clusterer : kAllClusterers) {
    TrainOptions options;
    options.k = 8;
    options.L = 3;
    options.clusterer = clusterer;
    options.seed = 5;
    options.threads = 1;
    const std::vector<std::uint8_t> one = TrainVocabulary(set, options).vocabulary->NativeImage();
    options.threads = 2;
    const std::vector<std::uint8_t> two = TrainVocabulary(set, options).vocabulary->NativeImage();
    EXPECT_TRUE(one == two) << ClustererName(clusterer);
    options.seed = 6;
    const std::vector<std::uint8_t> other = TrainVocabulary(set, options).vocabulary->NativeImage();
    EXPECT_FALSE(one == other) << ClustererName(clusterer) << ": the seed changes nothing";
  }
}

TEST(Train, IdfIsLogOfImagesOverImagesWithTheWord) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet set = RealDescriptors(folder, 8);
  TrainOptions options;
  options.k = 6;
  options.L = 3;
  const TrainResult result = TrainVocabulary(set, options);
  const Vocabulary& voc = *result.vocabulary;
  std::vector<WordId> words(set.size());
  voc.Quantize(set.descriptors.data(), set.size(), words.data());
  std::vector<std::set<std::size_t>> images(voc.num_words());
  for (std::size_t image = 0; image < set.num_images(); ++image) {
    for (std::size_t i = set.image_offsets[image]; i < set.image_offsets[image + 1]; ++i) {
      images[words[i]].insert(image);
    }
  }
  const double n = static_cast<double>(set.num_images());
  for (WordId w = 0; w < voc.num_words(); ++w) {
    const double expected = images[w].empty() ? 0.0 : std::log(n / images[w].size());
    ASSERT_NEAR(voc.word_weight(w), expected, 1e-9) << "word " << w;
  }
}

TEST(Train, ConsistentHasNoMismatchAndNoDeadWords) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet set = RealDescriptors(folder, 25);
  TrainOptions options;
  options.k = 10;
  options.L = 3;
  options.clusterer = Clusterer::kConsistent;
  const TrainResult result = TrainVocabulary(set, options);
  ASSERT_EQ(result.training_words.size(), set.size());
  std::vector<WordId> words(set.size());
  result.vocabulary->Quantize(set.descriptors.data(), set.size(), words.data());
  std::size_t mismatched = 0;
  std::vector<std::size_t> reached(result.vocabulary->num_words(), 0);
  for (std::size_t i = 0; i < set.size(); ++i) {
    mismatched += words[i] != result.training_words[i];
    ++reached[words[i]];
  }
  EXPECT_EQ(mismatched, 0u);
  EXPECT_EQ(result.stats.mismatched, 0u);
  EXPECT_EQ(std::count(reached.begin(), reached.end(), 0u), 0);
  EXPECT_EQ(result.stats.dead_words, 0u);

  // Plain HBRB on the same data reports its mismatch the same way.
  options.clusterer = Clusterer::kHbrb;
  const TrainResult hbrb = TrainVocabulary(set, options);
  result.vocabulary->Quantize(set.descriptors.data(), set.size(), words.data());
  hbrb.vocabulary->Quantize(set.descriptors.data(), set.size(), words.data());
  std::size_t hbrb_mismatched = 0;
  for (std::size_t i = 0; i < set.size(); ++i)
    hbrb_mismatched += words[i] != hbrb.training_words[i];
  EXPECT_EQ(hbrb_mismatched, hbrb.stats.mismatched);
}

TEST(Train, CancellationStopsARunningBuild) {
  const TrainingSet set = PlantedClusters(32, 400, 40, 13, nullptr);
  TrainOptions options;
  options.k = 8;
  options.L = 4;
  std::atomic<bool> cancel{false};
  std::size_t reports = 0;
  TrainCallbacks callbacks;
  callbacks.cancel = &cancel;
  callbacks.progress_interval_seconds = 0;
  callbacks.on_progress = [&](const TrainProgress& p) {
    ++reports;
    EXPECT_LE(p.descriptors_processed, p.descriptors_total);
    if (reports == 3) cancel = true;
  };
  try {
    TrainVocabulary(set, options, callbacks);
    FAIL() << "training was not cancelled";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCancelled);
  }
  EXPECT_GE(reports, 3u);

  TrainCallbacks refuse;
  refuse.progress_interval_seconds = 0;
  refuse.keep_going = [] { return false; };
  try {
    TrainVocabulary(set, options, refuse);
    FAIL() << "training was not cancelled";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCancelled);
  }
}

TEST(Train, RejectsBadInput) {
  TrainOptions options;
  EXPECT_THROW(TrainVocabulary(TrainingSet(), options), Error);
  const TrainingSet set = PlantedClusters(2, 5, 1, 1, nullptr);
  options.k = 1;
  try {
    TrainVocabulary(set, options);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("k"), std::string::npos);
  }
  EXPECT_THROW(ParseClusterer("kmeans"), Error);
  for (Clusterer c : kAllClusterers) EXPECT_EQ(ParseClusterer(ClustererName(c)), c);
}

}  // namespace
}  // namespace hbrb
