// The database registry's start-up: it removes only the temporary files the
// snapshot writer makes, refuses names that could collide with them, and one
// database that cannot be recovered never takes the others down.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hbrb/core/vocabulary.h"
#include "hbrb/place/place_store.h"
#include "hbrb/server/database_registry.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb::server {
namespace {

namespace fs = std::filesystem;

DatabaseRegistryOptions InDirectory(const std::string& data_dir) {
  DatabaseRegistryOptions options;
  options.data_dir = data_dir;
  return options;
}

TEST(DatabaseRegistry, InterruptedSnapshotPatternIsExact) {
  EXPECT_TRUE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.1234.0"));
  EXPECT_TRUE(DatabaseRegistry::IsInterruptedSnapshot("a.b-c_d.hbrbdb.tmp.7.12"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("keep.hbrbdb.tmp.1.hbrbdb"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("keep.hbrbdb.tmp.1.wal"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.12"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.1.2.x"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot(".hbrbdb.tmp.1.2"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.wal.dropped-at-40"));
}

TEST(DatabaseRegistry, NamesThatCouldCollideAreRefused) {
  for (const char* name : {"keep.hbrbdb.tmp.1", "x.hbrbdb", "y.wal", "z.tmp.3"}) {
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { DatabaseRegistry::ValidateName(name); }, &message),
              ErrorCode::kInvalidArgument)
        << name;
  }
  EXPECT_NO_THROW(DatabaseRegistry::ValidateName("keep.tmp1"));
  EXPECT_NO_THROW(DatabaseRegistry::ValidateName("robot-7.map_2"));
}

TEST(DatabaseRegistry, StartupRemovesOnlyTheWritersTemporaries) {
  testing::TempDir dir;
  const fs::path data = dir.path() / "data";
  {
    DatabaseRegistry registry(InDirectory(data.string()));
    registry.Recover();
    registry.Create("map", 7, ScoringType::kL1);
    registry.Release();
  }
  // A snapshot a crash interrupted, and a file an older server may have made
  // for a database whose name now is reserved: only the first goes.
  std::ofstream(data / "map.hbrbdb.tmp.99.0") << "half a snapshot";
  std::ofstream(data / "keep.hbrbdb.tmp.1.hbrbdb") << "not ours to delete";
  DatabaseRegistry registry(InDirectory(data.string()));
  const std::vector<DatabaseRecoveryOutcome> outcomes = registry.Recover();
  EXPECT_FALSE(fs::exists(data / "map.hbrbdb.tmp.99.0"));
  EXPECT_TRUE(fs::exists(data / "keep.hbrbdb.tmp.1.hbrbdb"));
  ASSERT_EQ(outcomes.size(), 2u);
  std::size_t recovered = 0;
  for (const DatabaseRecoveryOutcome& outcome : outcomes) recovered += outcome.recovered ? 1 : 0;
  EXPECT_EQ(recovered, 1u);
  EXPECT_NO_THROW(registry.Get("map"));
  // The other is listed as unavailable with an error, its file untouched.
  ASSERT_EQ(registry.Unavailable().size(), 1u);
  EXPECT_EQ(registry.Unavailable()[0].first, "keep.hbrbdb.tmp.1");
}

TEST(DatabaseRegistry, WordIdsBeyondTheServedVocabularyMakeOnlyThatDatabaseUnavailable) {
  testing::TempDir dir;
  const fs::path data = dir.path() / "data";
  {
    DatabaseRegistry registry(InDirectory(data.string()));
    registry.Recover();
    registry.Create("good", 7, ScoringType::kL1)->Add({{1, 1.0}});
    // Checksum-valid files whose word id only the vocabulary's word count
    // (800) can refuse.
    registry.Create("bad", 7, ScoringType::kL1)->Add({{1, 0.5}, {900, 0.5}});
    registry.Release();
  }
  const std::string bad_log = PlaceStore::LogPath(data.string(), "bad");
  const VocabularyWords served{7, 800};
  {
    // Recovered with the served vocabulary: refused at start.
    DatabaseRegistry registry(InDirectory(data.string()));
    const std::vector<DatabaseRecoveryOutcome> outcomes = registry.Recover(served);
    ASSERT_EQ(outcomes.size(), 2u);
    EXPECT_EQ(outcomes[0].name, "bad");
    EXPECT_FALSE(outcomes[0].recovered);
    EXPECT_NE(outcomes[0].error.find(bad_log + ": offset "), std::string::npos)
        << outcomes[0].error;
    EXPECT_NE(outcomes[0].error.find("word id 900 beyond the 800 words"), std::string::npos)
        << outcomes[0].error;
    EXPECT_TRUE(outcomes[1].recovered) << outcomes[1].error;
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Get("bad", served); }, &message),
              ErrorCode::kDataLoss);
    EXPECT_NE(message.find(bad_log), std::string::npos) << message;
    EXPECT_EQ(registry.Get("good", served)->size(), 1u);
    registry.Release();
  }
  // Recovered without a vocabulary (or while another was served): refused
  // by the first call serving its vocabulary, and from then on.
  DatabaseRegistry registry(InDirectory(data.string()));
  for (const DatabaseRecoveryOutcome& outcome : registry.Recover()) {
    EXPECT_TRUE(outcome.recovered) << outcome.name << ": " << outcome.error;
  }
  EXPECT_NO_THROW(registry.Get("bad", VocabularyWords{8, 800}));  // Not its vocabulary.
  EXPECT_NO_THROW(registry.Get("bad", VocabularyWords{7, 901}));
  std::string message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Get("bad", served); }, &message),
            ErrorCode::kDataLoss);
  EXPECT_NE(message.find(bad_log + ": offset "), std::string::npos) << message;
  EXPECT_NE(message.find("word id 900 beyond the 800 words of vocabulary 00000007"),
            std::string::npos)
      << message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Get("bad"); }), ErrorCode::kDataLoss);
  ASSERT_EQ(registry.Unavailable().size(), 1u);
  EXPECT_EQ(registry.Unavailable()[0].first, "bad");
  EXPECT_EQ(registry.Get("good", served)->size(), 1u);
  // Its files are left as they were, and it can be dropped.
  EXPECT_TRUE(fs::exists(bad_log));
  registry.Drop("bad");
  EXPECT_FALSE(fs::exists(bad_log));
}

TEST(DatabaseRegistry, LimitsAreResourceExhaustedNamingTheLimit) {
  testing::TempDir dir;
  DatabaseRegistryOptions options = InDirectory((dir.path() / "data").string());
  options.max_databases = 3;
  options.store.max_entries = 2;
  options.store.max_metadata_bytes = 16;
  DatabaseRegistry registry(options);
  registry.Recover();
  for (const char* name : {"a", "b", "c"}) registry.Create(name, 7, ScoringType::kL1);
  std::string message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { registry.Create("d", 7, ScoringType::kL1); }, &message),
            ErrorCode::kResourceExhausted);
  EXPECT_NE(message.find("--max-databases 3"), std::string::npos) << message;
  // A drop makes room again.
  registry.Drop("c");
  EXPECT_NO_THROW(registry.Create("d", 7, ScoringType::kL1));

  const std::shared_ptr<PlaceStore> store = registry.Get("a");
  EXPECT_EQ(testing::ErrorCodeOf(
                [&] {
                  store->Add({{1, 1.0}}, {0, std::string(17, 'm')});
                },
                &message),
            ErrorCode::kResourceExhausted);
  EXPECT_NE(message.find("max_metadata_bytes"), std::string::npos) << message;
  EXPECT_EQ(store->size(), 0u);
  store->Add({{1, 1.0}}, {0, std::string(16, 'm')});
  store->Add({{2, 1.0}});
  EXPECT_EQ(testing::ErrorCodeOf(
                [&] {
                  store->Add({{3, 1.0}});
                },
                &message),
            ErrorCode::kResourceExhausted);
  EXPECT_NE(message.find("max_entries 2"), std::string::npos) << message;
  EXPECT_EQ(store->next_id(), 2u);  // The refused add took no id.
  store->Erase(0);
  EXPECT_EQ(store->Add({{3, 1.0}}), 2u);
}

TEST(DatabaseRegistry, ReadOnlyDetectorsNeverReplaceTheWritersOne) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(6, 2, 3), "v");
  DatabaseRegistry registry;
  const auto store = registry.Create("walk", vocabulary->checksum(), vocabulary->scoring());
  LoopDetectorOptions writer_options;
  const auto writer = registry.Detector("walk", store, vocabulary, writer_options, false);
  EXPECT_EQ(registry.Detector("walk", store, vocabulary, writer_options, false), writer);
  // A reader with the writer's options shares its detector; with others it
  // gets one of its own, and the writer keeps its own.
  EXPECT_EQ(registry.Detector("walk", store, vocabulary, writer_options, true), writer);
  LoopDetectorOptions other;
  other.temporal_consistency = 1;
  const auto reader = registry.Detector("walk", store, vocabulary, other, true);
  EXPECT_NE(reader, writer);
  EXPECT_EQ(registry.Detector("walk", store, vocabulary, writer_options, false), writer);
  // Dropped and recreated: the detector goes with the database.
  registry.Drop("walk");
  EXPECT_EQ(testing::ErrorCodeOf(
                [&] { registry.Detector("walk", store, vocabulary, writer_options, false); }),
            ErrorCode::kNotFound);
  const auto recreated = registry.Create("walk", vocabulary->checksum(), vocabulary->scoring());
  EXPECT_NE(registry.Detector("walk", recreated, vocabulary, writer_options, false), writer);
}

}  // namespace
}  // namespace hbrb::server
