// The place database on its own: inverted index queries against a brute-force
// scan with hbrb::Score, erasure, max_id, min_score, snapshots, concurrency.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <thread>

#include "hbrb/core/scoring.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/place/place_store.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"
#include "test_support.h"

namespace hbrb {
namespace {

class DatabaseTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = Vocabulary::FromSpec(testing::RandomTreeSpec(6, 3, 11), "random");
  }
  BowVector Image(std::uint32_t seed, std::size_t n = 150) const {
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(n, seed);
    BowVector bow;
    vocabulary_->Transform(descriptors.data(), n, &bow);
    return bow;
  }
  VocabularyPtr vocabulary_;
};

// Every entry sharing a word, scored with hbrb::Score, best first, ties by id.
std::vector<std::pair<EntryId, double>> BruteForce(const std::vector<BowVector>& entries,
                                                   const std::vector<bool>& erased,
                                                   const BowVector& query, ScoringType scoring,
                                                   const DatabaseQueryOptions& options) {
  std::vector<std::pair<EntryId, double>> all;
  for (EntryId id = 0; id < entries.size(); ++id) {
    if (erased[id] || (options.max_id && id >= *options.max_id)) continue;
    bool shares = false;
    for (const BowEntry& a : query) {
      for (const BowEntry& b : entries[id]) shares = shares || a.word == b.word;
    }
    if (!shares) continue;
    const double score = Score(query, entries[id], scoring);
    if (score >= options.min_score) all.emplace_back(id, score);
  }
  std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) {
    return a.second != b.second ? a.second > b.second : a.first < b.first;
  });
  if (all.size() > options.max_results) all.resize(options.max_results);
  return all;
}

TEST_F(DatabaseTest, QueryMatchesBruteForceScoring) {
  PlaceStore database(vocabulary_->checksum(), vocabulary_->scoring());
  std::vector<BowVector> entries;
  std::vector<bool> erased;
  for (std::uint32_t i = 0; i < 60; ++i) {
    entries.push_back(Image(100 + i, 20 + i % 7 * 10));
    erased.push_back(false);
    EXPECT_EQ(database.Add(entries.back(), {static_cast<double>(i), "frame"}), i);
  }
  for (EntryId id : {3u, 17u, 42u}) {
    database.Erase(id);
    erased[id] = true;
  }
  EXPECT_EQ(database.size(), 57u);
  EXPECT_EQ(database.next_id(), 60u);
  EXPECT_FALSE(database.Contains(17));
  EXPECT_THROW(database.Erase(17), Error);

  for (std::uint32_t q = 0; q < 5; ++q) {
    const BowVector query = Image(100 + q * 11, 40);
    for (const DatabaseQueryOptions& options :
         {DatabaseQueryOptions{}, DatabaseQueryOptions{5, EntryId{30}, 0.0},
          DatabaseQueryOptions{100, std::nullopt, 0.05}}) {
      const auto expected = BruteForce(entries, erased, query, database.scoring(), options);
      const auto results = database.Query(query, options);
      ASSERT_EQ(results.size(), expected.size());
      for (std::size_t i = 0; i < results.size(); ++i) {
        EXPECT_EQ(results[i].entry, expected[i].first);
        EXPECT_EQ(results[i].score, expected[i].second);
        if (options.max_id) {
          EXPECT_LT(results[i].entry, *options.max_id);
        }
        EXPECT_GE(results[i].common_words, 1u);
        EXPECT_EQ(results[i].metadata.timestamp, static_cast<double>(results[i].entry));
      }
    }
  }
}

// Random sparse vectors over `words` words, L1-normalised.
BowVector SyntheticVector(std::mt19937& random, std::size_t length, WordId words) {
  std::uniform_int_distribution<WordId> word(0, words - 1);
  std::uniform_real_distribution<double> value(0.1, 1.0);
  std::vector<WordId> ids;
  for (std::size_t i = 0; i < length; ++i) ids.push_back(word(random));
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  BowVector bow;
  double sum = 0;
  for (WordId id : ids) {
    bow.push_back({id, value(random)});
    sum += bow.back().value;
  }
  for (BowEntry& entry : bow) entry.value /= sum;
  return bow;
}

TEST_F(DatabaseTest, QueryOverManyBlocksMatchesBruteForce) {
  // Enough entries for the scoring to run over several blocks of ids, with
  // erased stretches (whole empty blocks among them) and limits inside blocks.
  std::mt19937 random(5);
  for (ScoringType type : {ScoringType::kL1, ScoringType::kKL, ScoringType::kChiSquare}) {
    PlaceStore database(1, type);
    std::vector<BowVector> entries;
    std::vector<bool> erased;
    for (std::uint32_t i = 0; i < 30000; ++i) {
      entries.push_back(SyntheticVector(random, 12, 3000));
      erased.push_back(false);
      database.Add(entries.back());
    }
    for (EntryId id = 9000; id < 18000; ++id) {
      database.Erase(id);
      erased[id] = true;
    }
    for (EntryId id = 20000; id < 30000; id += 3) {
      database.Erase(id);
      erased[id] = true;
    }
    for (std::uint32_t q = 0; q < 3; ++q) {
      const BowVector query = SyntheticVector(random, 40, 3000);
      for (const DatabaseQueryOptions& options : {DatabaseQueryOptions{25, std::nullopt, 0.0},
                                                  DatabaseQueryOptions{7, EntryId{21000}, 0.0},
                                                  DatabaseQueryOptions{1, EntryId{100}, 0.0}}) {
        std::vector<std::pair<EntryId, double>> expected;
        if (type == ScoringType::kKL) {
          // Lowest first for the divergence.
          for (EntryId id = 0; id < entries.size(); ++id) {
            if (erased[id] || (options.max_id && id >= *options.max_id)) continue;
            bool shares = false;
            for (const BowEntry& a : query) {
              for (const BowEntry& b : entries[id]) shares = shares || a.word == b.word;
            }
            if (shares) expected.emplace_back(id, Score(query, entries[id], type));
          }
          std::sort(expected.begin(), expected.end(), [](const auto& a, const auto& b) {
            return a.second != b.second ? a.second < b.second : a.first < b.first;
          });
          if (expected.size() > options.max_results) expected.resize(options.max_results);
        } else {
          expected = BruteForce(entries, erased, query, type, options);
        }
        const auto results = database.Query(query, options);
        ASSERT_EQ(results.size(), expected.size()) << ScoringName(type);
        for (std::size_t i = 0; i < results.size(); ++i) {
          EXPECT_EQ(results[i].entry, expected[i].first) << ScoringName(type) << " rank " << i;
          EXPECT_EQ(results[i].score, expected[i].second) << ScoringName(type) << " rank " << i;
        }
      }
    }
  }
}

TEST_F(DatabaseTest, EveryScoringTypeEqualsScore) {
  for (ScoringType type :
       {ScoringType::kL1, ScoringType::kL2, ScoringType::kChiSquare, ScoringType::kKL,
        ScoringType::kBhattacharyya, ScoringType::kDotProduct}) {
    PlaceStore database(1, type);
    std::vector<BowVector> entries;
    for (std::uint32_t i = 0; i < 25; ++i) {
      BowVector bow = Image(900 + i, 60);
      NormalizeForScoring(&bow, type);
      entries.push_back(bow);
      database.Add(bow);
    }
    BowVector query = Image(905, 60);
    NormalizeForScoring(&query, type);
    DatabaseQueryOptions options;
    options.max_results = 100;
    options.min_score = -1e300;
    const auto results = database.Query(query, options);
    ASSERT_FALSE(results.empty()) << ScoringName(type);
    for (std::size_t i = 0; i < results.size(); ++i) {
      EXPECT_EQ(results[i].score, Score(query, entries[results[i].entry], type))
          << ScoringName(type);
      if (i == 0) continue;
      if (type == ScoringType::kKL) {
        EXPECT_LE(results[i - 1].score, results[i].score);
      } else {
        EXPECT_GE(results[i - 1].score, results[i].score);
      }
    }
    // Every normalised score but the dot product is best for the image itself.
    if (type != ScoringType::kDotProduct) {
      EXPECT_EQ(results[0].entry, 5u) << ScoringName(type);
    }
  }
}

TEST_F(DatabaseTest, IdenticalImageRanksFirst) {
  PlaceStore database(vocabulary_->checksum(), vocabulary_->scoring());
  for (std::uint32_t i = 0; i < 20; ++i) database.Add(Image(500 + i));
  const auto results = database.Query(Image(507));
  ASSERT_FALSE(results.empty());
  EXPECT_EQ(results[0].entry, 7u);
  EXPECT_DOUBLE_EQ(results[0].score, 1.0);
}

TEST_F(DatabaseTest, RejectsUnsortedVectors) {
  PlaceStore database(1, ScoringType::kL1);
  EXPECT_THROW(database.Add(BowVector{{5, 0.5}, {2, 0.5}}), Error);
  EXPECT_THROW(database.Query(BowVector{{5, 0.5}, {5, 0.5}}), Error);
}

TEST_F(DatabaseTest, SnapshotRoundTripsAndRejectsCorruption) {
  PlaceStore database(vocabulary_->checksum(), vocabulary_->scoring());
  for (std::uint32_t i = 0; i < 10; ++i) {
    database.Add(Image(i), {i * 0.5, "meta" + std::to_string(i)});
  }
  database.Erase(4);
  const std::vector<std::uint8_t> bytes = database.Serialize();
  auto copy = PlaceStore::Deserialize(bytes.data(), bytes.size(), "snapshot");
  EXPECT_EQ(copy->vocabulary_checksum(), database.vocabulary_checksum());
  EXPECT_EQ(copy->size(), 9u);
  EXPECT_EQ(copy->next_id(), 10u);
  EXPECT_FALSE(copy->Contains(4));
  const BowVector query = Image(6);
  const auto a = database.Query(query);
  const auto b = copy->Query(query);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].entry, b[i].entry);
    EXPECT_EQ(a[i].score, b[i].score);
    EXPECT_EQ(a[i].metadata.data, b[i].metadata.data);
  }
  EXPECT_EQ(copy->Add(Image(99)), 10u);

  std::vector<std::uint8_t> flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  EXPECT_THROW(PlaceStore::Deserialize(flipped.data(), flipped.size(), "flipped"), Error);
  EXPECT_THROW(PlaceStore::Deserialize(bytes.data(), bytes.size() - 9, "short"), Error);
  EXPECT_THROW(PlaceStore::Deserialize(bytes.data(), 6, "tiny"), Error);
}

TEST_F(DatabaseTest, ConcurrentAddsAndQueries) {
  PlaceStore database(vocabulary_->checksum(), vocabulary_->scoring());
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (std::uint32_t i = 0; i < 50; ++i) {
        database.Add(Image(t * 1000 + i, 30));
        database.Query(Image(t * 7 + i, 30));
      }
    });
  }
  for (auto& thread : threads) thread.join();
  EXPECT_EQ(database.size(), 200u);
  EXPECT_EQ(database.next_id(), 200u);
}

TEST_F(DatabaseTest, GeometryIsKeptButNotReturnedByQueries) {
  PlaceStore database(1, ScoringType::kL1);
  database.Add(Image(1), {}, "first");
  database.Add(Image(2));
  EXPECT_EQ(database.Geometry(0), std::optional<std::string>("first"));
  EXPECT_EQ(database.Geometry(1), std::optional<std::string>(""));
  EXPECT_FALSE(database.Geometry(2).has_value());
  const std::vector<std::uint8_t> bytes = database.Serialize();
  auto copy = PlaceStore::Deserialize(bytes.data(), bytes.size(), "snapshot");
  EXPECT_EQ(copy->Geometry(0), std::optional<std::string>("first"));
  database.Erase(0);
  EXPECT_FALSE(database.Geometry(0).has_value());
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

// A snapshot whose checksum is right but whose one entry holds `word`.
std::vector<std::uint8_t> SnapshotWithWord(WordId word) {
  PlaceStore small(7, ScoringType::kL1);
  small.Add({{3, 1.0}});
  std::vector<std::uint8_t> bytes = small.Serialize();
  // Layout: 8 magic, 4 version, 4 checksum, 4 scoring, 8 next id, then the
  // entry: 1 tag, 8 id, 8 time stamp, 4 + 0 metadata, 4 word count, 4 word id.
  const std::size_t word_at = 8 + 4 + 4 + 4 + 8 + 1 + 8 + 8 + 4 + 4;
  std::memcpy(bytes.data() + word_at, &word, 4);
  const std::uint32_t crc = Crc32c(bytes.data(), bytes.size() - 4);
  std::memcpy(bytes.data() + bytes.size() - 4, &crc, 4);
  return bytes;
}

TEST(DatabaseWordIds, CraftedHugeWordIdIsCorruptNotAnAllocation) {
  const std::vector<std::uint8_t> good = SnapshotWithWord(3);
  EXPECT_EQ(PlaceStore::Deserialize(good.data(), good.size(), "good")->size(), 1u);
  for (WordId word : {WordId{0xFFFFFFF0u}, WordId{kMaxWords}}) {
    const std::vector<std::uint8_t> bad = SnapshotWithWord(word);
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { PlaceStore::Deserialize(bad.data(), bad.size(), "bad"); },
                                   &message),
              ErrorCode::kCorrupt)
        << word;
    EXPECT_NE(message.find("beyond"), std::string::npos) << message;
  }
  PlaceStore database(7, ScoringType::kL1);
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database.Add({{0xFFFFFFF0u, 1.0}});
            }),
            ErrorCode::kInvalidArgument);
  EXPECT_EQ(database.size(), 0u);
}

TEST(DatabaseWordIds, LargestWordIdIsIndexedAndFound) {
  PlaceStore database(7, ScoringType::kL1);
  const EntryId far = database.Add({{kMaxWords - 1, 1.0}});
  const EntryId near = database.Add({{5, 0.5}, {kMaxWords - 1, 0.5}});
  const std::vector<DatabaseQueryResult> results = database.Query({{kMaxWords - 1, 1.0}}, {});
  ASSERT_EQ(results.size(), 2u);
  EXPECT_EQ(results[0].entry, far);
  EXPECT_EQ(results[1].entry, near);
  database.Erase(far);
  EXPECT_EQ(database.Query({{kMaxWords - 1, 1.0}}, {}).size(), 1u);
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

// Random sorted vectors over `words` ids, with a few ids far beyond (other
// posting chunks).
std::vector<BowVector> SpreadVectors(std::size_t count, std::uint32_t seed) {
  std::mt19937 random(seed);
  std::uniform_int_distribution<WordId> word(0, 20'000);
  std::uniform_int_distribution<WordId> far(5'000'000, 5'000'100);
  std::uniform_real_distribution<double> value(0.01, 1.0);
  std::vector<BowVector> vectors(count);
  for (BowVector& bow : vectors) {
    std::vector<WordId> ids;
    for (int i = 0; i < 30; ++i) ids.push_back(word(random));
    if (random() % 4 == 0) ids.push_back(far(random));
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    for (WordId id : ids) bow.push_back({id, value(random)});
  }
  return vectors;
}

TEST(PlaceIndexBatch, BatchInsertAnswersAsInsertsOneByOne) {
  const std::vector<BowVector> vectors = SpreadVectors(9'300, 5);
  for (ScoringType scoring : {ScoringType::kL1, ScoringType::kDotProduct}) {
    PlaceIndex one_by_one(7, scoring);
    PlaceIndex batched(7, scoring);
    std::vector<std::pair<EntryId, PlaceEntryPtr>> small, large;
    for (std::size_t i = 0; i < 9'000; ++i) {
      auto entry = std::make_shared<PlaceEntry>();
      entry->bow = vectors[i];
      entry->metadata.data = std::to_string(i);
      const EntryId id = 2 * i + 1;  // Ids with gaps.
      one_by_one.Insert(id, entry);
      (i < 100 ? small : large).emplace_back(id, entry);
    }
    batched.InsertBatch(small);  // A few entries: one by one.
    // Out of order: refused whole, nothing indexed.
    std::vector<std::pair<EntryId, PlaceEntryPtr>> backwards = {large[1], large[0]};
    EXPECT_EQ(testing::ErrorCodeOf([&] { batched.InsertBatch(backwards); }),
              ErrorCode::kInvalidArgument);
    EXPECT_EQ(batched.size(), 100u);
    batched.InsertBatch(large);  // Staged, over lists the first batch made.
    for (std::size_t i = 9'000; i < vectors.size(); ++i) {
      auto entry = std::make_shared<PlaceEntry>();
      entry->bow = vectors[i];
      one_by_one.Insert(2 * i + 1, entry);
      batched.Insert(2 * i + 1, entry);
    }
    for (EntryId id = 1; id < 4'000; id += 37) {
      EXPECT_EQ(one_by_one.Erase(id), batched.Erase(id));
    }
    ASSERT_EQ(batched.size(), one_by_one.size());
    ASSERT_EQ(batched.next_id(), one_by_one.next_id());
    DatabaseQueryOptions options;
    options.max_results = 40;
    const std::vector<BowVector> queries = SpreadVectors(60, 6);
    for (std::size_t q = 0; q < queries.size(); ++q) {
      const auto expected = one_by_one.Query(queries[q], options);
      const auto got = batched.Query(queries[q], options);
      ASSERT_EQ(got.size(), expected.size()) << q;
      ASSERT_FALSE(got.empty()) << q;
      for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].entry, expected[i].entry) << q << " " << i;
        EXPECT_EQ(got[i].score, expected[i].score) << q << " " << i;  // Bit for bit.
        EXPECT_EQ(got[i].common_words, expected[i].common_words) << q << " " << i;
        EXPECT_EQ(got[i].metadata.data, expected[i].metadata.data) << q << " " << i;
      }
    }
  }
}

}  // namespace
}  // namespace hbrb
