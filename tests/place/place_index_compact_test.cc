// The compact place index (delta-coded ids, 16-bit weights, scores taken from
// the entries' own vectors) against two oracles: the index it replaced
// (BaselinePlaceIndex, 12-byte postings) and a scan of every entry's vector
// with hbrb::Score. Results must be identical: ids, order, scores bit for
// bit, words in common.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "baseline_place_index.h"
#include "hbrb/core/scoring.h"
#include "hbrb/eval/loop_eval.h"
#include "hbrb/place/place_index.h"
#include "hbrb/util/image_list.h"
#include "loops_test_util.h"
#include "random_bow.h"
#include "test_support.h"

namespace hbrb {
namespace {

constexpr ScoringType kAllTypes[] = {ScoringType::kL1,
                                     ScoringType::kL2,
                                     ScoringType::kChiSquare,
                                     ScoringType::kKL,
                                     ScoringType::kBhattacharyya,
                                     ScoringType::kDotProduct};

// The compact index, the baseline and the entries' vectors, kept in step.
class Indexes {
 public:
  explicit Indexes(ScoringType type) : compact_(1, type), baseline_(type), type_(type) {}

  void Insert(EntryId id, BowVector bow) {
    auto entry = std::make_shared<PlaceEntry>();
    entry->bow = std::move(bow);
    entry->metadata.data = "entry " + std::to_string(id);
    compact_.Insert(id, entry);
    baseline_.Insert(id, entry);
    live_[id] = entry;
  }
  // Through the batch path of both (sized and staged from 256 entries on).
  void InsertBatch(EntryId first, std::vector<BowVector> bows, EntryId stride = 1) {
    std::vector<std::pair<EntryId, PlaceEntryPtr>> batch;
    for (std::size_t i = 0; i < bows.size(); ++i) {
      auto entry = std::make_shared<PlaceEntry>();
      entry->bow = std::move(bows[i]);
      const EntryId id = first + i * stride;
      entry->metadata.data = "entry " + std::to_string(id);
      batch.emplace_back(id, entry);
      live_[id] = entry;
    }
    compact_.InsertBatch(batch);
    baseline_.InsertBatch(batch);
  }
  void Erase(EntryId id) {
    const bool erased = live_.erase(id) != 0;
    EXPECT_EQ(compact_.Erase(id), erased) << id;
    EXPECT_EQ(baseline_.Erase(id), erased) << id;
  }
  const std::map<EntryId, PlaceEntryPtr>& live() const { return live_; }
  const PlaceIndex& compact() const { return compact_; }
  const BaselinePlaceIndex& baseline() const { return baseline_; }

  // Checks one query against both oracles.
  void ExpectSameResults(const BowVector& query, const DatabaseQueryOptions& options,
                         const std::string& what) const {
    const auto got = compact_.Query(query, options);
    const auto baseline = baseline_.Query(query, options);
    const auto scanned = Scan(query, options);
    ASSERT_EQ(got.size(), baseline.size()) << what;
    ASSERT_EQ(got.size(), scanned.size()) << what;
    for (std::size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].entry, baseline[i].entry) << what << " rank " << i;
      EXPECT_EQ(got[i].entry, scanned[i].entry) << what << " rank " << i;
      // Bit for bit: both are hbrb::Score of the same vectors.
      EXPECT_EQ(got[i].score, baseline[i].score) << what << " rank " << i;
      EXPECT_EQ(got[i].score, scanned[i].score) << what << " rank " << i;
      EXPECT_EQ(got[i].common_words, baseline[i].common_words) << what << " rank " << i;
      EXPECT_EQ(got[i].common_words, scanned[i].common_words) << what << " rank " << i;
      EXPECT_EQ(got[i].metadata.data, "entry " + std::to_string(got[i].entry)) << what;
      if (options.max_id) {
        EXPECT_LT(got[i].entry, *options.max_id) << what;
      }
    }
  }

 private:
  // Every live entry sharing a word, scored from its vector, best first.
  std::vector<DatabaseQueryResult> Scan(const BowVector& query,
                                        const DatabaseQueryOptions& options) const {
    const bool divergence = type_ == ScoringType::kKL;
    std::vector<DatabaseQueryResult> all;
    for (const auto& [id, entry] : live_) {
      if (options.max_id && id >= *options.max_id) continue;
      std::size_t common = 0;
      std::size_t j = 0;
      for (const BowEntry& word : query) {
        while (j < entry->bow.size() && entry->bow[j].word < word.word) ++j;
        if (j < entry->bow.size() && entry->bow[j].word == word.word) ++common;
      }
      if (common == 0) continue;
      const double score = Score(query, entry->bow, type_);
      if (divergence || score >= options.min_score) all.push_back({id, score, common, {}});
    }
    std::sort(all.begin(), all.end(), [&](const auto& a, const auto& b) {
      if (a.score != b.score) return divergence ? a.score < b.score : a.score > b.score;
      return a.entry < b.entry;
    });
    if (all.size() > options.max_results) all.resize(options.max_results);
    return all;
  }

  PlaceIndex compact_;
  BaselinePlaceIndex baseline_;
  ScoringType type_;
  std::map<EntryId, PlaceEntryPtr> live_;
};

// `length` distinct words below `words`, tf-idf-like values (a small count
// times an idf of 1..10), normalised for `type`.
BowVector RandomBow(std::mt19937& random, std::size_t length, WordId words, ScoringType type) {
  return testing::RandomBow(random, {.words_per_vector = length,
                                     .vocabulary_words = words,
                                     .extra_count_p = 0.6,
                                     .min_idf = 1,
                                     .max_idf = 10,
                                     .scoring = type});
}

std::vector<DatabaseQueryOptions> QueryOptions(EntryId next_id) {
  return {DatabaseQueryOptions{},
          DatabaseQueryOptions{1, std::nullopt, 0.0},
          DatabaseQueryOptions{300, std::nullopt, 0.0},
          DatabaseQueryOptions{7, next_id / 2 + 3, 0.0},
          DatabaseQueryOptions{25, EntryId{16384 + 17}, 0.0},
          DatabaseQueryOptions{25, EntryId{40000 + 17}, 0.0},
          DatabaseQueryOptions{50, std::nullopt, 0.02},
          DatabaseQueryOptions{100000, std::nullopt, -1e300}};
}

TEST(CompactPlaceIndex, RandomVectorsMatchTheOraclesForEveryScoringType) {
  for (ScoringType type : kAllTypes) {
    SCOPED_TRACE(ScoringName(type));
    std::mt19937 random(17 + static_cast<int>(type));
    Indexes indexes(type);
    // Over several blocks of ids (the index scores 16384 at a time), a whole
    // block never used: one by one, then a staged batch, then one by one
    // again; lists of a few to a few hundred postings.
    EntryId id = 0;
    for (; id < 3000; ++id) indexes.Insert(id, RandomBow(random, 20 + id % 40, 4000, type));
    std::vector<BowVector> batch;
    for (int i = 0; i < 12000; ++i) batch.push_back(RandomBow(random, 10 + i % 30, 4000, type));
    id = 40000;
    indexes.InsertBatch(id, std::move(batch));
    id += 12000;
    for (; id < 57000; ++id) indexes.Insert(id, RandomBow(random, 30, 4000, type));
    // Near-ties: the same vector under many ids.
    const BowVector twin = RandomBow(random, 40, 4000, type);
    for (int i = 0; i < 40; ++i) indexes.Insert(id++, twin);
    // Erases: a stretch, a stride, the first and the last ids.
    for (EntryId e = 44000; e < 50000; ++e) indexes.Erase(e);
    for (EntryId e = 1; e < 3000; e += 7) indexes.Erase(e);
    indexes.Erase(0);
    indexes.Erase(id - 1);
    indexes.Erase(123456);  // Never added.
    for (int q = 0; q < 6; ++q) {
      const BowVector query = q == 0 ? twin : RandomBow(random, 15 + 30 * q, 4000, type);
      for (const DatabaseQueryOptions& options : QueryOptions(id)) {
        indexes.ExpectSameResults(query, options, "query " + std::to_string(q));
      }
    }
    EXPECT_LT(indexes.compact().posting_bytes(), indexes.baseline().posting_bytes());
  }
}

TEST(CompactPlaceIndex, WeightsWithoutACodeAndNegativeQueryValuesStayExact) {
  // Weights no 16-bit code holds (negative, tiny, huge, -0) and queries with
  // negative values: those entries are scored from their vectors whatever
  // the codes say. KL is left out: its logarithms of negative values are NaN.
  for (ScoringType type : kAllTypes) {
    if (type == ScoringType::kKL) continue;
    SCOPED_TRACE(ScoringName(type));
    std::mt19937 random(91);
    Indexes indexes(type);
    const double odd_values[] = {-0.25, 1e-12, 5e3, -0.0, 0.0, 3.0e-9, 31.99, 32.0};
    for (EntryId id = 0; id < 3000; ++id) {
      BowVector bow = RandomBow(random, 25, 600, type);
      if (id % 5 == 0) bow[id % bow.size()].value = odd_values[id / 5 % std::size(odd_values)];
      indexes.Insert(id, std::move(bow));
    }
    for (EntryId e = 0; e < 3000; e += 10) indexes.Erase(e);
    for (int q = 0; q < 4; ++q) {
      BowVector query = RandomBow(random, 60, 600, type);
      if (q % 2 == 1) {
        for (std::size_t i = 0; i < query.size(); i += 3) query[i].value = -query[i].value;
      }
      for (const DatabaseQueryOptions& options :
           {DatabaseQueryOptions{10, std::nullopt, 0.0},
            DatabaseQueryOptions{40, EntryId{1500}, -1e300},
            DatabaseQueryOptions{3000, std::nullopt, -1e300}}) {
        indexes.ExpectSameResults(query, options, "query " + std::to_string(q));
      }
    }
  }
}

TEST(CompactPlaceIndex, FarApartIdsAndErasesThatMergeGaps) {
  // Ids up to the largest (5-byte distances), erased first, middle and last
  // in their lists so that gaps merge into longer varints, and lists emptied
  // whole and filled again.
  for (ScoringType type : {ScoringType::kL1, ScoringType::kKL}) {
    SCOPED_TRACE(ScoringName(type));
    std::mt19937 random(5);
    Indexes indexes(type);
    std::vector<EntryId> ids;
    for (EntryId id = 0; id < 100; ++id) ids.push_back(id * 40'000'000);
    for (EntryId id = 0; id < 300; ++id) ids.push_back(4'000'000'000 + id * 90'001);
    for (EntryId id : ids) indexes.Insert(id, RandomBow(random, 12, 50, type));
    std::vector<BowVector> batch;
    for (int i = 0; i < 300; ++i) batch.push_back(RandomBow(random, 12, 50, type));
    indexes.InsertBatch(kMaxEntryId - 300, std::move(batch), 1);
    ids.push_back(kMaxEntryId);
    indexes.Insert(kMaxEntryId, RandomBow(random, 12, 50, type));
    for (std::size_t i = 0; i < ids.size(); i += 3) indexes.Erase(ids[i]);
    for (EntryId id = kMaxEntryId - 300; id < kMaxEntryId; id += 2) indexes.Erase(id);
    std::mt19937 queries(6);
    for (int q = 0; q < 5; ++q) {
      const BowVector query = RandomBow(queries, 10, 50, type);
      indexes.ExpectSameResults(query, {20, std::nullopt, 0.0}, "query " + std::to_string(q));
      indexes.ExpectSameResults(query, {20, EntryId{4'000'000'000}, 0.0},
                                "query " + std::to_string(q) + " max_id");
    }
    // Every entry erased: no list is left holding bytes, only the table of
    // lists an index with one word of one entry made and erased has too.
    std::vector<EntryId> live;
    for (const auto& [id, entry] : indexes.live()) live.push_back(id);
    for (EntryId id : live) indexes.Erase(id);
    PlaceIndex fresh(1, type);
    auto one = std::make_shared<PlaceEntry>();
    one->bow = {{7, 0.5}};
    fresh.Insert(3, one);
    fresh.Erase(3);
    EXPECT_EQ(indexes.compact().posting_bytes(), fresh.posting_bytes());
    EXPECT_TRUE(indexes.compact().Query(RandomBow(queries, 10, 50, type)).empty());
  }
}

TEST(CompactPlaceIndex, ConcurrentQueriesOfSeveralIndexesMatchTheBaseline) {
  // Threads querying two indexes of different scoring types in turn (each
  // thread reusing its scratch space from query to query and from one index
  // to the other), against the baseline's results for the same queries.
  constexpr ScoringType kTypes[] = {ScoringType::kL1, ScoringType::kKL};
  std::mt19937 random(5);
  std::vector<std::unique_ptr<Indexes>> indexes;
  for (ScoringType type : kTypes) {
    indexes.push_back(std::make_unique<Indexes>(type));
    std::vector<BowVector> batch;
    for (int i = 0; i < 36000; ++i) batch.push_back(RandomBow(random, 30, 3000, type));
    indexes.back()->InsertBatch(0, std::move(batch));
  }
  struct Case {
    const Indexes* indexes;
    BowVector query;
    DatabaseQueryOptions options;
    std::vector<DatabaseQueryResult> expected;
  };
  std::vector<Case> cases;
  for (int q = 0; q < 40; ++q) {
    const Indexes& one = *indexes[q % 2];
    Case c{&one,
           RandomBow(random, 20 + q, 3000, kTypes[q % 2]),
           DatabaseQueryOptions{static_cast<std::size_t>(1 + q % 12), std::nullopt, 0.0},
           {}};
    if (q % 5 == 4) c.options.max_id = EntryId{20000};
    c.expected = one.baseline().Query(c.query, c.options);
    ASSERT_FALSE(c.expected.empty());
    cases.push_back(std::move(c));
  }
  constexpr int kThreads = 4;
  std::vector<int> mismatches(kThreads, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      for (int round = 0; round < 3; ++round) {
        for (std::size_t i = 0; i < cases.size(); ++i) {
          const Case& c = cases[(i * (t + 1) + round) % cases.size()];
          const auto got = c.indexes->compact().Query(c.query, c.options);
          bool same = got.size() == c.expected.size();
          for (std::size_t r = 0; same && r < got.size(); ++r) {
            same = got[r].entry == c.expected[r].entry && got[r].score == c.expected[r].score &&
                   got[r].common_words == c.expected[r].common_words;
          }
          mismatches[t] += same ? 0 : 1;
        }
      }
    });
  }
  for (std::thread& thread : threads) thread.join();
  for (int t = 0; t < kThreads; ++t) EXPECT_EQ(mismatches[t], 0) << "thread " << t;
}

TEST(CompactPlaceIndex, ListBytesDependOnContentsNotOnHowTheyWereInserted) {
  // A list's allocation is a function of the bytes it holds: one by one,
  // batched, or grown and shrunk by erases, the same postings take the same
  // bytes.
  std::mt19937 random(8);
  std::vector<BowVector> bows;
  for (int i = 0; i < 2000; ++i) bows.push_back(RandomBow(random, 40, 5000, ScoringType::kL1));
  PlaceIndex one_by_one(1, ScoringType::kL1), batched(1, ScoringType::kL1),
      erased(1, ScoringType::kL1);
  std::vector<std::pair<EntryId, PlaceEntryPtr>> batch;
  for (EntryId id = 0; id < bows.size(); ++id) {
    auto entry = std::make_shared<PlaceEntry>();
    entry->bow = bows[id];
    one_by_one.Insert(id, entry);
    batch.emplace_back(id, entry);
    erased.Insert(2 * id, entry);
    auto extra = std::make_shared<PlaceEntry>();
    extra->bow = bows[(id * 7) % bows.size()];
    erased.Insert(2 * id + 1, extra);
  }
  batched.InsertBatch(batch);
  for (EntryId id = 0; id < bows.size(); ++id) erased.Erase(2 * id + 1);
  EXPECT_EQ(one_by_one.posting_bytes(), batched.posting_bytes());
  // Ids twice as far apart: the same bytes but where a distance crossed 127.
  EXPECT_GE(erased.posting_bytes(), one_by_one.posting_bytes());
  // Under half the bytes of 12-byte postings, the tables of lists included.
  BaselinePlaceIndex baseline(ScoringType::kL1);
  baseline.InsertBatch(batch);
  EXPECT_LT(one_by_one.posting_bytes(), baseline.posting_bytes() / 2);
}

std::vector<BowVector> RealVectors(const std::vector<Frame>& frames, const Vocabulary& vocabulary,
                                   ScoringType type) {
  std::vector<BowVector> bows;
  for (const Frame& frame : frames) {
    BowVector bow;
    vocabulary.Transform(frame.descriptors.data(), frame.descriptors.size() / 32, &bow);
    NormalizeForScoring(&bow, type);
    bows.push_back(std::move(bow));
  }
  return bows;
}

TEST(CompactPlaceIndex, RealDescriptorsMatchTheOraclesForEveryScoringType) {
  HBRB_REQUIRE_DATA(vocabulary_path, "interop/dbow3-k10L5/vocabulary.yml.gz");
  HBRB_REQUIRE_DATA(rtabmap, "eval/rtabmap-loops/images");
  HBRB_REQUIRE_DATA(kitti, "eval/kitti07");
  const VocabularyPtr vocabulary = testing::InteropVocabulary();
  ASSERT_NE(vocabulary, nullptr);
  std::vector<Frame> frames = testing::RtabmapFrames();
  ASSERT_FALSE(frames.empty());
  std::vector<std::string> kitti_images = ListImages({kitti.string()});
  ASSERT_FALSE(kitti_images.empty());
  std::vector<Frame> kitti_frames = ExtractFrames(kitti_images, OrbOptions{}, 0);
  frames.insert(frames.end(), kitti_frames.begin(), kitti_frames.end());
  for (ScoringType type : kAllTypes) {
    SCOPED_TRACE(ScoringName(type));
    const std::vector<BowVector> bows = RealVectors(frames, *vocabulary, type);
    Indexes indexes(type);
    // Each image under three ids (as repeated visits), ids with gaps.
    EntryId id = 0;
    for (int copy = 0; copy < 3; ++copy) {
      for (const BowVector& bow : bows) {
        indexes.Insert(id, bow);
        id += 1 + id % 3;
      }
    }
    std::vector<EntryId> live;
    for (const auto& [entry, value] : indexes.live()) live.push_back(entry);
    for (std::size_t i = 0; i < live.size(); i += 5) indexes.Erase(live[i]);
    for (std::size_t q = 0; q < bows.size(); q += 9) {
      const std::string what = "image " + std::to_string(q);
      indexes.ExpectSameResults(bows[q], {10, std::nullopt, 0.0}, what);
      indexes.ExpectSameResults(bows[q], {5, EntryId{q * 2}, 0.0}, what + " max_id");
      indexes.ExpectSameResults(bows[q], {2000, std::nullopt, -1e300}, what + " all");
    }
  }
}

}  // namespace
}  // namespace hbrb
