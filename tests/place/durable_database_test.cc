// DurableDatabase: recovery from its snapshot and write-ahead log, damaged
// files, compaction, a full disk.
#include "hbrb/place/durable_database.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "hbrb/io/io.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

BowVector Vector(std::uint32_t seed, std::size_t words = 40) {
  std::mt19937 random(seed);
  std::uniform_int_distribution<WordId> word(0, 4999);
  std::vector<WordId> ids;
  while (ids.size() < words) ids.push_back(word(random));
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  BowVector bow;
  for (WordId id : ids) bow.push_back({id, 1.0 / static_cast<double>(ids.size())});
  return bow;
}

std::vector<std::uint8_t> ReadAll(const std::string& path) { return ReadFileBytes(path); }

void WriteAll(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
}

// Every observable part of a database: ids, vectors (through queries),
// metadata and geometry.
void ExpectSameDatabase(const Database& a, const Database& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.next_id(), b.next_id());
  EXPECT_EQ(a.Serialize(), b.Serialize());
  for (EntryId id = 0; id < a.next_id(); ++id) {
    ASSERT_EQ(a.Contains(id), b.Contains(id)) << id;
    EXPECT_EQ(a.Geometry(id), b.Geometry(id)) << id;
  }
}

class DurableDatabaseTest : public ::testing::Test {
 protected:
  std::string dir() const { return dir_.path().string(); }
  std::string snapshot() const { return DurableDatabase::SnapshotPath(dir(), "map"); }
  std::string log() const { return DurableDatabase::LogPath(dir(), "map"); }

  // A database with adds and erases, closed without compaction (as after a
  // crash): the log holds every mutation.
  std::unique_ptr<Database> Populate(std::size_t adds, const DurabilityOptions& options = {}) {
    auto expected = std::make_unique<Database>(99, ScoringType::kL1);
    auto durable = DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1, options);
    auto database = durable->database();
    for (std::uint32_t i = 0; i < adds; ++i) {
      EntryMetadata metadata{static_cast<double>(i), "image-" + std::to_string(i)};
      const std::string geometry = i % 2 ? "geometry-" + std::to_string(i) : "";
      EXPECT_EQ(database->Add(Vector(i), metadata, geometry), i);
      expected->Add(Vector(i), metadata, geometry);
      if (i % 5 == 4) {
        database->Erase(i - 2);
        expected->Erase(i - 2);
      }
    }
    return expected;
  }

  testing::TempDir dir_;
};

TEST_F(DurableDatabaseTest, ReplaysTheLogAfterACrash) {
  const auto expected = Populate(30);
  EXPECT_GT(fs::file_size(log()), 0u);
  DatabaseRecovery recovery;
  auto reopened = DurableDatabase::Open(dir(), "map", {}, &recovery);
  EXPECT_EQ(recovery.snapshot_entries, 0u);
  EXPECT_EQ(recovery.replayed_adds, 30u);
  EXPECT_EQ(recovery.replayed_erases, 6u);
  EXPECT_EQ(recovery.skipped_records, 0u);
  EXPECT_EQ(recovery.log.dropped_bytes, 0u);
  ExpectSameDatabase(*reopened->database(), *expected);
  // It goes on where it stopped: ids are not reused.
  EXPECT_EQ(reopened->database()->Add(Vector(1000)), 30u);
}

TEST_F(DurableDatabaseTest, CompactionEmptiesTheLogAndKeepsEverything) {
  const auto expected = Populate(20);
  {
    auto durable = DurableDatabase::Open(dir(), "map");
    durable->Compact();
    EXPECT_EQ(durable->log_bytes(), 0u);
    EXPECT_EQ(fs::file_size(log()), 0u);
  }
  DatabaseRecovery recovery;
  auto reopened = DurableDatabase::Open(dir(), "map", {}, &recovery);
  EXPECT_EQ(recovery.snapshot_entries, expected->size());
  EXPECT_EQ(recovery.log.records, 0u);
  ExpectSameDatabase(*reopened->database(), *expected);
}

TEST_F(DurableDatabaseTest, ACrashBetweenSnapshotAndLogResetDuplicatesNothing) {
  const auto expected = Populate(25);
  const std::vector<std::uint8_t> full_log = ReadAll(log());
  {
    auto durable = DurableDatabase::Open(dir(), "map");
    durable->Compact();
  }
  // The snapshot is new but the log still holds everything it covers.
  WriteAll(log(), full_log);
  DatabaseRecovery recovery;
  auto reopened = DurableDatabase::Open(dir(), "map", {}, &recovery);
  EXPECT_EQ(recovery.replayed_adds + recovery.replayed_erases, 0u);
  EXPECT_EQ(recovery.skipped_records, recovery.log.records);
  ExpectSameDatabase(*reopened->database(), *expected);
}

TEST_F(DurableDatabaseTest, AutomaticCompactionBoundsTheLog) {
  DurabilityOptions options;
  options.compact_log_bytes = 4096;
  const auto expected = Populate(200, options);
  EXPECT_LT(fs::file_size(log()), 2 * std::max<std::uintmax_t>(4096, fs::file_size(snapshot())));
  DatabaseRecovery recovery;
  auto reopened = DurableDatabase::Open(dir(), "map", options, &recovery);
  EXPECT_GT(recovery.snapshot_entries, 0u);
  ExpectSameDatabase(*reopened->database(), *expected);
}

TEST_F(DurableDatabaseTest, EveryTruncationOfTheLogRecoversAPrefix) {
  Populate(12);
  const std::vector<std::uint8_t> full = ReadAll(log());
  const std::vector<std::uint8_t> base_snapshot = ReadAll(snapshot());
  std::size_t previous_adds = 0;
  for (std::size_t cut = 0; cut <= full.size(); cut += 7) {
    WriteAll(log(), std::vector<std::uint8_t>(full.begin(), full.begin() + cut));
    WriteAll(snapshot(), base_snapshot);
    DatabaseRecovery recovery;
    auto reopened = DurableDatabase::Open(dir(), "map", {}, &recovery);
    // A prefix of the history: entries only ever appear in id order.
    const std::size_t adds = reopened->database()->next_id();
    EXPECT_GE(adds, previous_adds) << "cut at " << cut;
    previous_adds = adds;
    EXPECT_EQ(recovery.log.valid_bytes + recovery.log.dropped_bytes, cut);
    EXPECT_EQ(fs::file_size(log()), recovery.log.valid_bytes);
    if (recovery.log.dropped_bytes > 0) {
      EXPECT_FALSE(recovery.log.reason.empty());
    }
  }
  EXPECT_EQ(previous_adds, 12u);
}

TEST_F(DurableDatabaseTest, ABitFlipInTheLogDropsTheTailFromThere) {
  const auto expected = Populate(10);
  std::vector<std::uint8_t> bytes = ReadAll(log());
  const std::size_t flip = bytes.size() * 2 / 3;
  bytes[flip] ^= 0x10;
  WriteAll(log(), bytes);
  DatabaseRecovery recovery;
  auto reopened = DurableDatabase::Open(dir(), "map", {}, &recovery);
  EXPECT_GT(recovery.log.dropped_bytes, 0u);
  EXPECT_LE(recovery.log.valid_bytes, flip);
  EXPECT_NE(recovery.log.reason.find("checksum"), std::string::npos) << recovery.log.reason;
  // What survives is exactly the mutations before the damaged record.
  EXPECT_LT(reopened->database()->next_id(), expected->next_id());
  for (EntryId id = 0; id < reopened->database()->next_id(); ++id) {
    EXPECT_EQ(reopened->database()->Geometry(id), expected->Geometry(id)) << id;
  }
}

TEST_F(DurableDatabaseTest, ADamagedSnapshotIsAnErrorNamingTheFile) {
  Populate(5);
  {
    auto durable = DurableDatabase::Open(dir(), "map");
    durable->Compact();
  }
  const std::vector<std::uint8_t> good = ReadAll(snapshot());
  std::vector<std::uint8_t> flipped = good;
  flipped[good.size() / 2] ^= 0x01;
  for (const auto& damaged :
       {flipped, std::vector<std::uint8_t>(good.begin(), good.begin() + good.size() / 2),
        std::vector<std::uint8_t>{}}) {
    WriteAll(snapshot(), damaged);
    try {
      DurableDatabase::Open(dir(), "map");
      FAIL() << "a damaged snapshot was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt) << e.what();
      EXPECT_NE(std::string(e.what()).find(snapshot()), std::string::npos) << e.what();
    }
    // The damaged file is left for the operator.
    EXPECT_EQ(ReadAll(snapshot()), damaged);
  }
  EXPECT_EQ(testing::ErrorCodeOf([&] { DurableDatabase::Open(dir(), "missing"); }),
            ErrorCode::kNotFound);
}

TEST_F(DurableDatabaseTest, CreateRefusesAnExistingDatabaseAndReplacesAnOrphanLog) {
  Populate(4);
  EXPECT_EQ(
      testing::ErrorCodeOf([&] { DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1); }),
      ErrorCode::kAlreadyExists);
  // A drop interrupted after the snapshot went leaves the log alone.
  fs::remove(snapshot());
  auto fresh = DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1);
  EXPECT_EQ(fresh->database()->size(), 0u);
  fresh.reset();
  auto reopened = DurableDatabase::Open(dir(), "map");
  EXPECT_EQ(reopened->database()->size(), 0u);
  DurableDatabase::Remove(dir(), "map");
  EXPECT_FALSE(fs::exists(snapshot()));
  EXPECT_FALSE(fs::exists(log()));
}

TEST_F(DurableDatabaseTest, AFullDiskRefusesTheWriteAndKeepsTheDatabase) {
  auto durable = DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable->database();
  database->Add(Vector(1));
  durable->Compact();
  durable.reset();
  database.reset();
  // Writes to /dev/full fail with ENOSPC, as on a full disk.
  fs::remove(log());
  fs::create_symlink("/dev/full", log());
  auto full = DurableDatabase::Open(dir(), "map");
  auto on_full_disk = full->database();
  EXPECT_EQ(on_full_disk->size(), 1u);
  try {
    on_full_disk->Add(Vector(2));
    FAIL() << "an add was acknowledged on a full disk";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kResourceExhausted) << e.what();
    EXPECT_NE(std::string(e.what()).find("No space left"), std::string::npos) << e.what();
  }
  EXPECT_EQ(on_full_disk->size(), 1u);
  EXPECT_EQ(on_full_disk->next_id(), 1u);
  EXPECT_EQ(testing::ErrorCodeOf([&] { on_full_disk->Erase(0); }), ErrorCode::kResourceExhausted);
  EXPECT_TRUE(on_full_disk->Contains(0));
}

TEST_F(DurableDatabaseTest, AnUnwritableDirectoryIsAClearError) {
  const std::string file = (dir_.path() / "not-a-directory").string();
  WriteAll(file, {1, 2, 3});
  try {
    DurableDatabase::Create(file, "map", 99, ScoringType::kL1);
    FAIL() << "created a database inside a file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
  }
}

TEST_F(DurableDatabaseTest, ADroppedDatabaseRefusesWrites) {
  auto durable = DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable->database();
  durable->MarkDropped();
  EXPECT_EQ(testing::ErrorCodeOf([&] { database->Add(Vector(1)); }), ErrorCode::kNotFound);
  EXPECT_EQ(database->size(), 0u);
}

TEST_F(DurableDatabaseTest, ConcurrentWritersUnderGroupCommitAreAllDurable) {
  auto durable = DurableDatabase::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable->database();
  std::vector<std::thread> writers;
  for (std::uint32_t t = 0; t < 4; ++t) {
    writers.emplace_back([&, t] {
      for (std::uint32_t i = 0; i < 50; ++i) database->Add(Vector(t * 100 + i));
    });
  }
  for (auto& writer : writers) writer.join();
  const std::vector<std::uint8_t> before = database->Serialize();
  durable.reset();
  database.reset();
  auto reopened = DurableDatabase::Open(dir(), "map");
  EXPECT_EQ(reopened->database()->size(), 200u);
  EXPECT_EQ(reopened->database()->Serialize(), before);
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

TEST(DurableDatabaseDeferred, CommitCallbacksComeOnceDurableAndTheWritesStay) {
  testing::TempDir dir;
  std::atomic<int> committed{0};
  std::atomic<int> failed{0};
  std::vector<std::uint8_t> before;
  {
    auto durable = DurableDatabase::Create(dir.path().string(), "map", 99, ScoringType::kL1);
    auto database = durable->database();
    std::vector<std::thread> writers;
    for (std::uint32_t t = 0; t < 4; ++t) {
      writers.emplace_back([&, t] {
        for (std::uint32_t i = 0; i < 50; ++i) {
          database->AddDeferred(Vector(t * 100 + i), {}, {},
                                [&](EntryId, std::exception_ptr failure) {
                                  (failure ? failed : committed).fetch_add(1);
                                });
        }
      });
    }
    for (auto& writer : writers) writer.join();
    database->EraseDeferred(3, [&](EntryId id, std::exception_ptr failure) {
      EXPECT_EQ(id, 3u);
      (failure ? failed : committed).fetch_add(1);
    });
    EXPECT_THROW(database->EraseDeferred(3,
                                         [](EntryId, std::exception_ptr) {
                                           ADD_FAILURE() << "a refused erase was reported";
                                         }),
                 Error);
    before = database->Serialize();
  }
  EXPECT_EQ(committed.load(), 201);
  EXPECT_EQ(failed.load(), 0);
  auto reopened = DurableDatabase::Open(dir.path().string(), "map");
  EXPECT_EQ(reopened->database()->Serialize(), before);
  EXPECT_EQ(reopened->database()->size(), 199u);
}

}  // namespace
}  // namespace hbrb
