// Tests of the vocabulary trainer.
#include "hbrb/train/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "hbrb/features/features.h"
#include "hbrb/train/train_internal.h"
#include "hbrb/util/error.h"
#include "hbrb/util/simd.h"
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
  // At L = 5 the deepest nodes are small enough for the exact pairwise path.
  const TrainingSet set = PlantedClusters(64, 700, 30, 11, nullptr);
  for (const auto& [clusterer, depth] :
       std::vector<std::pair<Clusterer, int>>{{Clusterer::kHbrb, 3},
                                              {Clusterer::kKMajority, 3},
                                              {Clusterer::kLocalBrb, 3},
                                              {Clusterer::kConsistent, 3},
                                              {Clusterer::kHbrb, 5},
                                              {Clusterer::kConsistent, 5}}) {
    TrainOptions options;
    options.k = 8;
    options.L = depth;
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

// Real k-means iterations of every node: the stopping rule on the objective
// against the iteration cap, on real descriptors.
TEST(TrainStopping, RelativeToleranceOneStopsAfterTheFirstDecrease) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet set = RealDescriptors(folder, 12);
  TrainOptions options;
  options.k = 8;
  options.L = 3;
  options.clusterer = Clusterer::kHbrb;
  options.tolerance = 0;
  // Seeds, assignment, update (iteration 2), assignment, update (3): the
  // second update always lowers the objective by at most all of it.
  options.relative_tolerance = 1;
  const std::vector<std::uint8_t> by_rule = TrainVocabulary(set, options).vocabulary->NativeImage();
  options.relative_tolerance = 0;
  options.max_iterations = 3;
  const std::vector<std::uint8_t> by_cap = TrainVocabulary(set, options).vocabulary->NativeImage();
  EXPECT_TRUE(by_rule == by_cap);
  options.max_iterations = 4;
  const std::vector<std::uint8_t> one_more =
      TrainVocabulary(set, options).vocabulary->NativeImage();
  EXPECT_FALSE(by_rule == one_more) << "a fourth iteration changes nothing on this data";
}

// Consistent's Hamming polish stops by the same rule: with relative
// tolerance 1 it stops at its first decrease (after two assignments and
// updates), as a cap of 2 polish iterations does, and the result is still
// the query-time assignment.
TEST(TrainStopping, PolishStopsAfterItsFirstDecrease) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet set = RealDescriptors(folder, 12);
  TrainOptions options;
  options.k = 8;
  options.L = 3;
  options.clusterer = Clusterer::kConsistent;
  options.tolerance = 0;
  options.relative_tolerance = 1;
  const TrainResult by_rule = TrainVocabulary(set, options);
  // The real k-means of relative tolerance 1 is that of 3 iterations (see
  // RelativeToleranceOneStopsAfterTheFirstDecrease).
  options.relative_tolerance = 0;
  options.max_iterations = 3;
  options.polish_iterations = 2;
  const TrainResult by_cap = TrainVocabulary(set, options);
  EXPECT_TRUE(by_rule.vocabulary->NativeImage() == by_cap.vocabulary->NativeImage());
  options.polish_iterations = 100;
  const TrainResult polished = TrainVocabulary(set, options);
  EXPECT_FALSE(by_rule.vocabulary->NativeImage() == polished.vocabulary->NativeImage())
      << "the polish converges within two iterations everywhere on this data";
  EXPECT_EQ(by_rule.stats.mismatched, 0u);
  EXPECT_EQ(by_rule.stats.dead_words, 0u);
}

TEST(TrainStopping, EarlierStopKeepsConsistencyAndThreadIndependence) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  // Large enough for the root to be clustered by both threads together.
  const TrainingSet set = RealDescriptors(folder, 60);
  ASSERT_GT(set.size(), 40000u);
  for (Clusterer clusterer : {Clusterer::kConsistent, Clusterer::kHbrb}) {
    TrainOptions options;
    options.k = 10;
    options.L = 3;
    options.clusterer = clusterer;
    options.relative_tolerance = 0;
    options.threads = 2;
    const TrainResult converged = TrainVocabulary(set, options);
    options.relative_tolerance = 1e-2;
    options.threads = 1;
    const TrainResult one = TrainVocabulary(set, options);
    options.threads = 2;
    const TrainResult two = TrainVocabulary(set, options);
    const char* name = ClustererName(clusterer);
    EXPECT_TRUE(one.vocabulary->NativeImage() == two.vocabulary->NativeImage()) << name;
    EXPECT_EQ(one.training_words, two.training_words) << name;
    // The rule stops the iterations early on this data, so the trees differ.
    EXPECT_FALSE(one.vocabulary->NativeImage() == converged.vocabulary->NativeImage()) << name;
    if (clusterer == Clusterer::kConsistent) {
      EXPECT_EQ(two.stats.mismatched, 0u);
      EXPECT_EQ(two.stats.dead_words, 0u);
    }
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

// N_c^2 times the squared distance of the 0/1 vector x to the mean of the
// members `cluster` (N_c of them), exactly.
std::int64_t ScaledDistanceToMean(const std::uint8_t* x,
                                  const std::vector<const std::uint8_t*>& cluster) {
  const auto bit = [](const std::uint8_t* d, int i) { return (d[i / 8] >> (7 - i % 8)) & 1; };
  const std::int64_t n = static_cast<std::int64_t>(cluster.size());
  std::int64_t total = 0;
  for (int i = 0; i < 256; ++i) {
    std::int64_t ones = 0;
    for (const std::uint8_t* member : cluster) ones += bit(member, i);
    const std::int64_t diff = n * bit(x, i) - ones;
    total += diff * diff;
  }
  return total;
}

// Real k-means run to convergence (no tolerance, no relative rule) leaves
// every member nearest, exactly, to the mean of its own cluster. Small nodes
// take the exact pairwise path, larger ones the tables; both must satisfy it.
void ExpectConvergedKMeans(const TrainingSet& set, const std::string& what) {
  TrainOptions options;
  options.k = 10;
  options.L = 1;
  options.clusterer = Clusterer::kHbrb;
  options.tolerance = 0;
  options.relative_tolerance = 0;
  options.max_iterations = 100000;
  options.threads = 1;
  const TrainResult result = TrainVocabulary(set, options);
  ASSERT_EQ(result.training_words.size(), set.size()) << what;
  std::map<WordId, std::vector<const std::uint8_t*>> clusters;
  for (std::size_t i = 0; i < set.size(); ++i) {
    clusters[result.training_words[i]].push_back(set.descriptors.data() + i * 32);
  }
  ASSERT_EQ(clusters.size(), 10u) << what;
  std::size_t checked = 0;
  for (std::size_t i = 0; i < set.size(); ++i) {
    const std::uint8_t* x = set.descriptors.data() + i * 32;
    const auto& own = clusters[result.training_words[i]];
    const std::int64_t own_n = static_cast<std::int64_t>(own.size());
    const std::int64_t own_d = ScaledDistanceToMean(x, own);
    for (const auto& [word, other] : clusters) {
      if (word == result.training_words[i]) continue;
      const std::int64_t n = static_cast<std::int64_t>(other.size());
      // own_d / own_n^2 <= d / n^2, as exact integers.
      EXPECT_LE(own_d * n * n, ScaledDistanceToMean(x, other) * own_n * own_n)
          << what << ": member " << i << " is nearer the mean of word " << word;
      ++checked;
    }
  }
  EXPECT_EQ(checked, set.size() * 9) << what;
}

TEST(TrainKMeans, SmallAndLargeNodesConvergeToNearestMeans) {
  for (int m : {11, 40, 128, 129, 400}) {
    const std::vector<std::uint8_t> random =
        testing::RandomDescriptors(m, static_cast<std::uint32_t>(m));
    TrainingSet set;
    set.AddImage(random.data(), static_cast<std::size_t>(m));
    ExpectConvergedKMeans(set, "random, m = " + std::to_string(m));
  }
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet real = RealDescriptors(folder, 1);
  ASSERT_GT(real.size(), 400u);
  for (std::size_t m : {std::size_t{12}, std::size_t{100}, std::size_t{128}, std::size_t{300}}) {
    TrainingSet set;
    set.AddImage(real.descriptors.data(), m);
    ExpectConvergedKMeans(set, "real, m = " + std::to_string(m));
  }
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

// The message of the Error (kInvalidArgument) that fn throws; "" otherwise.
std::string InvalidArgumentMessage(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
    return e.what();
  }
  return "";
}

TEST(TrainOptions, CheckNamesTheFieldAndTheRange) {
  EXPECT_NO_THROW(TrainOptions().Check());
  struct Case {
    std::function<void(TrainOptions*)> set;
    std::string expected;  // Part of the message.
  };
  const std::vector<Case> cases = {
      {[](TrainOptions* o) { o->k = kTrainMinK - 1; }, "TrainOptions.k must be in 2..255, got 1"},
      {[](TrainOptions* o) { o->k = kTrainMaxK + 1; }, "TrainOptions.k must be in 2..255, got 256"},
      {[](TrainOptions* o) { o->L = kTrainMinL - 1; }, "TrainOptions.L must be in 1..10, got 0"},
      {[](TrainOptions* o) { o->L = kTrainMaxL + 1; }, "TrainOptions.L must be in 1..10, got 11"},
      {[](TrainOptions* o) { o->clusterer = static_cast<Clusterer>(9); },
       "TrainOptions.clusterer must be one of hbrb, kmajority, local-brb, consistent, got 9"},
      {[](TrainOptions* o) { o->max_iterations = 0; }, "TrainOptions.max_iterations must be >= 1"},
      {[](TrainOptions* o) { o->tolerance = -1; }, "TrainOptions.tolerance must be >= 0"},
      {[](TrainOptions* o) { o->tolerance = std::nan(""); }, "TrainOptions.tolerance must be >= 0"},
      {[](TrainOptions* o) { o->relative_tolerance = -0.5; },
       "TrainOptions.relative_tolerance must be in 0..1"},
      {[](TrainOptions* o) { o->relative_tolerance = 1.5; },
       "TrainOptions.relative_tolerance must be in 0..1"},
      {[](TrainOptions* o) { o->relative_tolerance = std::nan(""); },
       "TrainOptions.relative_tolerance must be in 0..1"},
      {[](TrainOptions* o) { o->seeding_candidates = 0; },
       "TrainOptions.seeding_candidates must be >= 1"},
      {[](TrainOptions* o) { o->polish_iterations = 0; },
       "TrainOptions.polish_iterations must be >= 1"},
      {[](TrainOptions* o) { o->threads = -1; }, "TrainOptions.threads must be >= 0, got -1"},
      {[](TrainOptions* o) { o->weighting = static_cast<WeightingType>(7); },
       "TrainOptions.weighting must be one of tf-idf"},
      {[](TrainOptions* o) { o->scoring = static_cast<ScoringType>(7); },
       "TrainOptions.scoring must be one of l1"},
      {[](TrainOptions* o) { o->simd = static_cast<SimdLevel>(7); },
       "TrainOptions.simd must be one of scalar, avx2, avx512, best, got 7"},
  };
  const TrainingSet set = PlantedClusters(2, 5, 1, 1, nullptr);
  for (const Case& c : cases) {
    TrainOptions options;
    c.set(&options);
    EXPECT_NE(InvalidArgumentMessage([&] { options.Check(); }).find(c.expected), std::string::npos)
        << c.expected;
    // TrainVocabulary checks the options the same way.
    EXPECT_NE(InvalidArgumentMessage([&] { TrainVocabulary(set, options); }).find(c.expected),
              std::string::npos)
        << c.expected;
  }
  TrainOptions edges;
  edges.k = kTrainMaxK;
  edges.L = kTrainMaxL;
  edges.tolerance = 0;
  edges.threads = 0;
  edges.relative_tolerance = 0;
  EXPECT_NO_THROW(edges.Check());
  edges.relative_tolerance = 1;
  EXPECT_NO_THROW(edges.Check());
}

TEST(TrainOptions, EqualityComparesEveryField) {
  TrainOptions a, b;
  EXPECT_EQ(a, b);
  b.simd = SimdLevel::kScalar;
  EXPECT_NE(a, b);
  b = a;
  b.seed = 1;
  EXPECT_NE(a, b);
  b = a;
  b.relative_tolerance = a.relative_tolerance / 2;
  EXPECT_NE(a, b);
}

TEST(TrainOptions, ParseClustererListsTheNames) {
  const std::string message = InvalidArgumentMessage([] { ParseClusterer("kmeans"); });
  EXPECT_NE(message.find("'kmeans'"), std::string::npos) << message;
  EXPECT_NE(message.find("hbrb, kmajority, local-brb, consistent"), std::string::npos) << message;
  EXPECT_STREQ(ClustererName(static_cast<Clusterer>(9)), "unknown");
}

// The levels this CPU runs, scalar first.
std::vector<SimdLevel> SupportedLevels() {
  std::vector<SimdLevel> levels;
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (CpuSupports(level)) levels.push_back(level);
  }
  return levels;
}

// Trains `set` at every supported level and expects the scalar level's
// vocabulary and training words from each.
void ExpectSameAtEveryLevel(const TrainingSet& set, TrainOptions options) {
  options.simd = SimdLevel::kScalar;
  const TrainResult reference = TrainVocabulary(set, options);
  const std::vector<std::uint8_t> image = reference.vocabulary->NativeImage();
  for (SimdLevel level : SupportedLevels()) {
    if (level == SimdLevel::kScalar) continue;
    options.simd = level;
    const TrainResult result = TrainVocabulary(set, options);
    EXPECT_TRUE(result.vocabulary->NativeImage() == image)
        << SimdLevelName(level) << " " << ClustererName(options.clusterer) << " k=" << options.k;
    EXPECT_TRUE(result.training_words == reference.training_words)
        << SimdLevelName(level) << " " << ClustererName(options.clusterer) << " k=" << options.k;
  }
}

TEST(TrainSimd, EveryLevelTrainsTheSameVocabulary) {
  if (SupportedLevels().size() == 1) GTEST_SKIP() << "this CPU runs the scalar level only";
  // The root (6400 members) uses byte tables, small nodes nibble tables; k = 8
  // takes the bounded assignment, k = 20 two lane groups.
  const TrainingSet set = PlantedClusters(32, 200, 30, 11, nullptr);
  for (Clusterer clusterer : kAllClusterers) {
    for (int k : {8, 20}) {
      TrainOptions options;
      options.k = k;
      options.L = 3;
      options.clusterer = clusterer;
      options.seed = 5;
      options.threads = 2;
      ExpectSameAtEveryLevel(set, options);
    }
  }
}

TEST(TrainSimd, EveryLevelTrainsTheSameVocabularyOnRealDescriptors) {
  if (SupportedLevels().size() == 1) GTEST_SKIP() << "this CPU runs the scalar level only";
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const TrainingSet set = RealDescriptors(folder, 10);
  for (Clusterer clusterer : kAllClusterers) {
    TrainOptions options;
    options.k = 10;
    options.L = 3;
    options.clusterer = clusterer;
    options.threads = 2;
    ExpectSameAtEveryLevel(set, options);
  }
}

// 64-byte aligned floats.
class AlignedFloats {
 public:
  explicit AlignedFloats(std::size_t n) : storage_(n + 16, 0.f) {}
  float* data() {
    const std::uintptr_t a = reinterpret_cast<std::uintptr_t>(storage_.data());
    return reinterpret_cast<float*>((a + 63) / 64 * 64);
  }

 private:
  std::vector<float> storage_;
};

// Expects the same bytes in two arrays of n T.
template <typename T>
void ExpectSameBits(const T* a, const T* b, std::size_t n, const std::string& what) {
  EXPECT_EQ(std::memcmp(a, b, n * sizeof(T)), 0) << what;
}

// Every kernel of a level against the scalar one, on random input, bit for bit.
TEST(TrainSimd, EveryKernelReturnsTheScalarBits) {
  using train_internal::kByteTableFloatsPerGroup;
  using train_internal::KernelsFor;
  using train_internal::kTableFloatsPerGroup;
  using train_internal::LaneGroups;
  using train_internal::TrainKernels;
  const TrainKernels& scalar = train_internal::ScalarTrainKernels();
  constexpr std::size_t m = 1001;  // Odd: the pairwise loop leaves one.
  const std::vector<std::uint8_t> x = testing::RandomDescriptors(m, 21);
  std::mt19937 rng(22);
  std::uniform_real_distribution<float> unit(0.f, 1.f);
  for (SimdLevel level : SupportedLevels()) {
    const TrainKernels& kernels = KernelsFor(level);
    const std::string name = SimdLevelName(level);
    for (int k : {3, 16, 20, 40}) {
      std::vector<float> centroids(static_cast<std::size_t>(k) * 256);
      for (float& c : centroids) c = unit(rng);
      const std::size_t groups = static_cast<std::size_t>(LaneGroups(k));
      for (bool bytes : {false, true}) {
        const std::string what = name + " k=" + std::to_string(k) + (bytes ? " bytes" : " nibbles");
        const std::size_t floats =
            groups * (bytes ? kByteTableFloatsPerGroup : kTableFloatsPerGroup);
        AlignedFloats t0(floats), t1(floats), b0(groups * 16), b1(groups * 16);
        const auto build =
            bytes ? &TrainKernels::build_byte_tables : &TrainKernels::build_nibble_tables;
        (scalar.*build)(centroids.data(), k, t0.data(), b0.data());
        (kernels.*build)(centroids.data(), k, t1.data(), b1.data());
        ExpectSameBits(t0.data(), t1.data(), floats, what + " tables");
        ExpectSameBits(b0.data(), b1.data(), groups * 16, what + " bias");
        const auto assign = bytes ? &TrainKernels::assign_real_bytes : &TrainKernels::assign_real;
        std::vector<std::uint8_t> l0(m), l1(m);
        std::vector<float> d0(m), d1(m);
        (scalar.*assign)(x.data(), m, t0.data(), b0.data(), k, l0.data(), d0.data());
        (kernels.*assign)(x.data(), m, t0.data(), b0.data(), k, l1.data(), d1.data());
        EXPECT_TRUE(l0 == l1) << what << " labels";
        ExpectSameBits(d0.data(), d1.data(), m, what + " distances");
        if (k > 16) continue;
        // The bounded assignment from stale bounds: some members kept, some
        // recomputed.
        std::vector<float> shifts(k), u0(m), u1, w0(m), w1;
        for (float& s : shifts) s = 0.1f * unit(rng);
        for (std::size_t i = 0; i < m; ++i) {
          l0[i] = static_cast<std::uint8_t>(rng() % k);
          u0[i] = 4.f * unit(rng);
          w0[i] = 4.f * unit(rng) + (i % 2 == 0 ? 4.f : 0.f);
        }
        l1 = l0;
        u1 = u0;
        w1 = w0;
        const std::size_t c0 =
            scalar.assign_real_bounded(x.data(), m, bytes, t0.data(), b0.data(), k, shifts.data(),
                                       l0.data(), u0.data(), w0.data());
        const std::size_t c1 =
            kernels.assign_real_bounded(x.data(), m, bytes, t0.data(), b0.data(), k, shifts.data(),
                                        l1.data(), u1.data(), w1.data());
        EXPECT_EQ(c0, c1) << what;
        EXPECT_GT(c0, 0u) << what;
        EXPECT_LT(c0, m) << what;
        EXPECT_TRUE(l0 == l1) << what << " bounded labels";
        ExpectSameBits(u0.data(), u1.data(), m, what + " upper");
        ExpectSameBits(w0.data(), w1.data(), m, what + " lower");
      }
      // Hamming kernels and bit counts.
      const std::vector<std::uint8_t> centres = testing::RandomDescriptors(k, 23 + k);
      std::vector<std::uint8_t> l0(m), l1(m);
      std::vector<std::uint32_t> h0(m), h1(m);
      scalar.assign_hamming(x.data(), m, centres.data(), k, l0.data(), h0.data());
      kernels.assign_hamming(x.data(), m, centres.data(), k, l1.data(), h1.data());
      EXPECT_TRUE(l0 == l1) << name << " hamming labels";
      EXPECT_TRUE(h0 == h1) << name << " hamming distances";
      scalar.hamming_to_point(x.data(), m, centres.data(), h0.data());
      kernels.hamming_to_point(x.data(), m, centres.data(), h1.data());
      EXPECT_TRUE(h0 == h1) << name << " hamming to point";
      std::vector<std::uint32_t> n0(static_cast<std::size_t>(k) * 256, 0), n1 = n0;
      scalar.accumulate_bits(x.data(), m, l0.data(), k, n0.data());
      kernels.accumulate_bits(x.data(), m, l0.data(), k, n1.data());
      EXPECT_TRUE(n0 == n1) << name << " bit counts";
      std::vector<std::uint8_t> moved = l0;
      for (std::size_t i = 0; i < m; i += 3) moved[i] = static_cast<std::uint8_t>(rng() % k);
      const std::size_t changed0 =
          scalar.update_bits_for_changed(x.data(), m, moved.data(), l0.data(), k, n0.data());
      const std::size_t changed1 =
          kernels.update_bits_for_changed(x.data(), m, moved.data(), l0.data(), k, n1.data());
      EXPECT_EQ(changed0, changed1) << name;
      EXPECT_TRUE(n0 == n1) << name << " updated bit counts";
    }
  }
}

}  // namespace
}  // namespace hbrb
