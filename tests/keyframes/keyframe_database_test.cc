// The keyframe database (steps 1-2) and the candidate selection (steps 3-4)
// against the brute-force reference on random graphs, and its limits.
#include "hbrb/keyframes/keyframe_database.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "hbrb/keyframes/keyframe_registry.h"
#include "keyframe_oracle.h"
#include "test_support.h"

namespace hbrb::keyframes {
namespace {

BowVector RandomBow(std::mt19937& rng, int vocabulary_words, int words) {
  std::set<WordId> chosen;
  std::uniform_int_distribution<int> word(0, vocabulary_words - 1);
  while (static_cast<int>(chosen.size()) < words) chosen.insert(static_cast<WordId>(word(rng)));
  BowVector bow;
  std::uniform_real_distribution<double> value(0.01, 1.0);
  double sum = 0;
  for (WordId w : chosen) {
    bow.push_back({w, value(rng)});
    sum += bow.back().value;
  }
  for (BowEntry& e : bow) e.value /= sum;  // L1-normalised, as Transform makes them.
  return bow;
}

// A random covisibility graph: each keyframe's neighbours, best first.
std::map<KeyFrameId, std::vector<KeyFrameId>> RandomGraph(std::mt19937& rng,
                                                          const std::vector<KeyFrameId>& ids) {
  std::map<KeyFrameId, std::vector<KeyFrameId>> graph;
  std::uniform_int_distribution<int> degree(0, 14);
  for (KeyFrameId id : ids) {
    std::vector<KeyFrameId> others = ids;
    std::shuffle(others.begin(), others.end(), rng);
    others.resize(std::min<std::size_t>(others.size(), static_cast<std::size_t>(degree(rng))));
    others.erase(std::remove(others.begin(), others.end(), id), others.end());
    others.push_back(id + 100000);  // A keyframe the database never held.
    graph[id] = others;
  }
  return graph;
}

TEST(KeyFrameDatabaseTest, SameCandidatesAsTheReferenceOnRandomGraphs) {
  std::mt19937 rng(7);
  int nonempty_loop = 0, nonempty_reloc = 0;
  for (int round = 0; round < 60; ++round) {
    const int vocabulary_words = 50 + 40 * (round % 5);
    KeyFrameDatabase database(ScoringType::kL1);
    std::vector<testing::OracleKeyFrame> held;
    std::uniform_int_distribution<int> words(1, 40);
    // Adds with erasures in between (slots are reused, order must hold).
    KeyFrameId next = static_cast<KeyFrameId>(round) * 1000;
    for (int step = 0; step < 80; ++step) {
      if (!held.empty() && rng() % 5 == 0) {
        const std::size_t victim = rng() % held.size();
        database.Erase(held[victim].id);
        held.erase(held.begin() + static_cast<std::ptrdiff_t>(victim));
        continue;
      }
      testing::OracleKeyFrame keyframe{next++, RandomBow(rng, vocabulary_words, words(rng))};
      database.Add(keyframe.id, keyframe.bow);
      held.push_back(keyframe);
    }
    ASSERT_EQ(database.size(), held.size());
    std::vector<KeyFrameId> ids;
    for (const auto& k : held) ids.push_back(k.id);
    const auto graph = RandomGraph(rng, ids);
    const auto covisibles = [&graph](KeyFrameId id) {
      auto it = graph.find(id);
      return it == graph.end() ? std::vector<KeyFrameId>{} : it->second;
    };
    for (int q = 0; q < 10; ++q) {
      const BowVector query = RandomBow(rng, vocabulary_words, words(rng));
      // Loop: exclude a query keyframe and some connected ones.
      std::set<KeyFrameId> excluded;
      if (!ids.empty()) {
        const KeyFrameId self = ids[rng() % ids.size()];
        excluded.insert(self);
        for (KeyFrameId n : graph.at(self)) excluded.insert(n);
      }
      const float min_score = std::uniform_real_distribution<float>(0.0f, 0.15f)(rng);
      const SharingKeyFrames loop_sharing = database.FindSharing(
          query, std::unordered_set<KeyFrameId>(excluded.begin(), excluded.end()));
      const std::vector<KeyFrameId> loop =
          SelectLoopCandidates(loop_sharing, min_score, covisibles);
      EXPECT_EQ(loop, testing::OracleCandidates(held, query, excluded, true, min_score,
                                                ScoringType::kL1, covisibles))
          << "round " << round << " query " << q;
      const SharingKeyFrames reloc_sharing = database.FindSharing(query, {});
      const std::vector<KeyFrameId> reloc =
          SelectRelocalizationCandidates(reloc_sharing, covisibles);
      EXPECT_EQ(reloc, testing::OracleCandidates(held, query, {}, false, 0.0f, ScoringType::kL1,
                                                 covisibles))
          << "round " << round << " query " << q;
      nonempty_loop += !loop.empty();
      nonempty_reloc += !reloc.empty();
    }
  }
  // The comparison means something only where candidates come up.
  EXPECT_GT(nonempty_loop, 100);
  EXPECT_GT(nonempty_reloc, 300);
}

TEST(KeyFrameDatabaseTest, StepTwoKeepsMoreThanEightTenthsOfTheMaximum) {
  KeyFrameDatabase database(ScoringType::kL1);
  // Query words 0..9; keyframe i shares words 0..i-1 (i = 1..10).
  BowVector query;
  for (WordId w = 0; w < 10; ++w) query.push_back({w, 0.1});
  for (KeyFrameId i = 1; i <= 10; ++i) {
    BowVector bow;
    for (WordId w = 0; w < i; ++w) bow.push_back({w, 1.0 / static_cast<double>(i)});
    database.Add(i, bow);
  }
  const SharingKeyFrames sharing = database.FindSharing(query, {});
  EXPECT_EQ(sharing.max_common_words, 10u);
  EXPECT_EQ(sharing.min_common_words, 8u);  // int(10 x 0.8f)
  ASSERT_EQ(sharing.scored.size(), 2u);     // 9 and 10 shared words.
  // Both first share word 0: order of addition.
  EXPECT_EQ(sharing.scored[0].id, 9u);
  EXPECT_EQ(sharing.scored[1].id, 10u);
  EXPECT_FLOAT_EQ(sharing.scored[1].score,
                  static_cast<float>(Score(query, *database.Find(10), ScoringType::kL1)));
  // Excluding 10 makes 9 the maximum: 9, int(7.2) = 7, so 8 and 9 words.
  const SharingKeyFrames without = database.FindSharing(query, {10});
  ASSERT_EQ(without.scored.size(), 2u);
  EXPECT_EQ(without.scored[0].id, 8u);
  EXPECT_EQ(without.scored[1].id, 9u);
}

TEST(KeyFrameDatabaseTest, RefusesDuplicatesUnknownIdsAndUnsortedBags) {
  KeyFrameDatabase database(ScoringType::kL1);
  database.Add(5, {{1, 0.5}, {3, 0.5}});
  EXPECT_EQ(testing::ErrorCodeOf([&] { database.Add(5, {{2, 1.0}}); }), ErrorCode::kAlreadyExists);
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database.Add(6, {{3, 0.5}, {1, 0.5}});
            }),
            ErrorCode::kInvalidArgument);
  EXPECT_EQ(testing::ErrorCodeOf([&] { database.Erase(6); }), ErrorCode::kNotFound);
  EXPECT_EQ(database.size(), 1u);
  EXPECT_EQ(database.postings(), 2u);
  database.Erase(5);
  EXPECT_EQ(database.postings(), 0u);
  EXPECT_TRUE(database.FindSharing({{1, 1.0}}, {}).scored.empty());
}

TEST(KeyFrameDatabaseTest, EveryLimitIsEnforcedAndLeavesTheDatabaseUnchanged) {
  KeyFrameDatabaseLimits limits;
  limits.max_keyframes = 3;
  limits.max_words_per_keyframe = 4;
  limits.max_postings = 9;
  limits.max_excluded = 2;
  KeyFrameDatabase database(ScoringType::kL1, limits);
  const BowVector four = {{1, 0.25}, {2, 0.25}, {3, 0.25}, {4, 0.25}};
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database.Add(1, {{1, .2}, {2, .2}, {3, .2}, {4, .2}, {5, .2}});
            }),
            ErrorCode::kResourceExhausted);
  database.Add(1, four);
  database.Add(2, four);
  EXPECT_EQ(testing::ErrorCodeOf([&] { database.Add(3, four); }), ErrorCode::kResourceExhausted);
  database.Add(3, {{1, 1.0}});
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database.Add(4, {{1, 1.0}});
            }),
            ErrorCode::kResourceExhausted);
  EXPECT_EQ(database.size(), 3u);
  EXPECT_EQ(database.postings(), 9u);
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database.FindSharing(four, {1, 2, 3});
            }),
            ErrorCode::kResourceExhausted);
  limits.max_excluded = 0;
  EXPECT_EQ(testing::ErrorCodeOf([&] { limits.Check(); }), ErrorCode::kInvalidArgument);
}

TEST(KeyFrameRegistryTest, BoundsDatabasesAndWordsOverAllDatabases) {
  KeyFrameRegistryLimits limits;
  limits.max_databases = 2;
  limits.max_total_postings = 5;
  KeyFrameRegistry registry(limits);
  auto a = registry.Create("a", 1, ScoringType::kL1);
  auto b = registry.Create("b", 1, ScoringType::kL1);
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Create("c", 1, ScoringType::kL1); }),
            ErrorCode::kResourceExhausted);
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Create("a", 1, ScoringType::kL1); }),
            ErrorCode::kAlreadyExists);
  a->Add(1, {{1, .5}, {2, .5}});
  b->Add(1, {{1, .5}, {2, .5}, {3, 0}});
  EXPECT_EQ(testing::ErrorCodeOf([&] { a->Add(2, {{4, 1.0}}); }), ErrorCode::kResourceExhausted);
  EXPECT_EQ(registry.total_postings(), 5u);
  registry.Drop("b");
  b.reset();
  EXPECT_EQ(registry.total_postings(), 2u);
  a->Add(2, {{4, 1.0}});
  a->Erase(1);
  EXPECT_EQ(registry.total_postings(), 1u);
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Get("b"); }), ErrorCode::kNotFound);
}

TEST(KeyFrameRegistryTest, QueryThenAddQueriesBeforeAddingAndScoresConnected) {
  KeyFrameRegistry registry;
  auto database = registry.Create("db", 1, ScoringType::kL1);
  database->Add(1, {{1, .5}, {2, .5}});
  database->Add(2, {{1, .5}, {3, .5}});
  std::vector<std::pair<KeyFrameId, float>> connected;
  const SharingKeyFrames sharing =
      database->QueryThenAdd(3, {{1, .5}, {2, .5}}, {2, 77}, false, &connected);
  ASSERT_EQ(sharing.scored.size(), 1u);  // 2 is excluded, 3 not yet held.
  EXPECT_EQ(sharing.scored[0].id, 1u);
  EXPECT_FLOAT_EQ(sharing.scored[0].score, 1.0f);
  ASSERT_EQ(connected.size(), 1u);  // 77 is not held.
  EXPECT_EQ(connected[0].first, 2u);
  EXPECT_FLOAT_EQ(connected[0].second, 0.5f);
  EXPECT_EQ(database->size(), 3u);
  EXPECT_EQ(testing::ErrorCodeOf([&] {
              database->QueryThenAdd(3, {{1, 1.0}}, {}, false, &connected);
            }),
            ErrorCode::kAlreadyExists);
  database->QueryThenAdd(3, {{1, 1.0}}, {}, true, &connected);  // Query only: fine.
  EXPECT_EQ(database->size(), 3u);
}

}  // namespace
}  // namespace hbrb::keyframes
