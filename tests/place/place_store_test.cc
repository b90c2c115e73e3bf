// PlaceStore on disk: recovery from its snapshot and write-ahead log, damaged
// files, compaction, a full disk.
#include "hbrb/place/place_store.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <thread>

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
void ExpectSameDatabase(const PlaceStore& a, const PlaceStore& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.next_id(), b.next_id());
  EXPECT_EQ(a.Serialize(), b.Serialize());
  for (EntryId id = 0; id < a.next_id(); ++id) {
    ASSERT_EQ(a.Contains(id), b.Contains(id)) << id;
    EXPECT_EQ(a.Geometry(id), b.Geometry(id)) << id;
  }
}

class PlaceStoreTest : public ::testing::Test {
 protected:
  std::string dir() const { return dir_.path().string(); }
  std::string snapshot() const { return PlaceStore::SnapshotPath(dir(), "map"); }
  std::string log() const { return PlaceStore::LogPath(dir(), "map"); }

  // A database with adds and erases, closed without compaction (as after a
  // crash): the log holds every mutation.
  std::unique_ptr<PlaceStore> Populate(std::size_t adds, const PlaceStoreOptions& options = {}) {
    auto expected = std::make_unique<PlaceStore>(99, ScoringType::kL1);
    auto durable = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1, options);
    auto database = durable;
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
    StoreResources::Default()->WaitIdle();  // Background compactions done.
    return expected;
  }

  testing::TempDir dir_;
};

TEST_F(PlaceStoreTest, ReplaysTheLogAfterACrash) {
  const auto expected = Populate(30);
  EXPECT_GT(fs::file_size(log()), 0u);
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
  EXPECT_EQ(recovery.snapshot_entries, 0u);
  EXPECT_EQ(recovery.replayed_adds, 30u);
  EXPECT_EQ(recovery.replayed_erases, 6u);
  EXPECT_EQ(recovery.skipped_records, 0u);
  EXPECT_EQ(recovery.log.dropped_bytes, 0u);
  ExpectSameDatabase(*reopened, *expected);
  // It goes on where it stopped: ids are not reused.
  EXPECT_EQ(reopened->Add(Vector(1000)), 30u);
}

TEST_F(PlaceStoreTest, CompactionEmptiesTheLogAndKeepsEverything) {
  const auto expected = Populate(20);
  {
    auto durable = PlaceStore::Open(dir(), "map");
    durable->Compact();
    EXPECT_EQ(durable->log_bytes(), 0u);
    EXPECT_EQ(fs::file_size(log()), 0u);
  }
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
  EXPECT_EQ(recovery.snapshot_entries, expected->size());
  EXPECT_EQ(recovery.log.records, 0u);
  ExpectSameDatabase(*reopened, *expected);
}

TEST_F(PlaceStoreTest, ACrashBetweenSnapshotAndLogResetDuplicatesNothing) {
  const auto expected = Populate(25);
  const std::vector<std::uint8_t> full_log = ReadAll(log());
  {
    auto durable = PlaceStore::Open(dir(), "map");
    durable->Compact();
  }
  // The snapshot is new but the log still holds everything it covers.
  WriteAll(log(), full_log);
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
  EXPECT_EQ(recovery.replayed_adds + recovery.replayed_erases, 0u);
  EXPECT_EQ(recovery.skipped_records, recovery.log.records);
  ExpectSameDatabase(*reopened, *expected);
}

TEST_F(PlaceStoreTest, AutomaticCompactionBoundsTheLog) {
  PlaceStoreOptions options;
  options.compact_log_bytes = 4096;
  const auto expected = Populate(200, options);
  EXPECT_LT(fs::file_size(log()), 2 * std::max<std::uintmax_t>(4096, fs::file_size(snapshot())));
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", options, nullptr, &recovery);
  EXPECT_GT(recovery.snapshot_entries, 0u);
  ExpectSameDatabase(*reopened, *expected);
}

// Writers are held only for the pointer swap that starts a compaction: adds
// are acknowledged while the snapshot is being written, land in the new log
// segment, and survive with the snapshot.
TEST_F(PlaceStoreTest, WritesGoOnWhileASnapshotIsWritten) {
  PlaceStoreOptions options;
  options.compact_log_bytes = std::uint64_t{1} << 40;  // Only the compaction below.
  auto store = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1, options);
  const std::string geometry(48 << 10, 'g');  // About 70 MB of snapshot in all.
  for (std::uint32_t i = 0; i < 1500; ++i) {
    store->AddDeferred(Vector(i), {}, geometry, [](EntryId, std::exception_ptr) {});
  }
  store->Add(Vector(1500));
  std::atomic<bool> compacted{false};
  std::thread compaction([&] {
    store->Compact();
    compacted = true;
  });
  const std::string next = PlaceStore::NextLogPath(dir(), "map");
  while (!fs::exists(next) && !compacted) std::this_thread::yield();
  std::size_t during = 0;
  for (std::uint32_t i = 0; i < 50; ++i) {
    EXPECT_EQ(store->Add(Vector(2000 + i)), 1501 + i);
    if (!compacted) ++during;
  }
  compaction.join();
  EXPECT_GT(during, 0u) << "no add was acknowledged while the snapshot was written";
  EXPECT_EQ(store->compactions(), 1u);
  EXPECT_FALSE(fs::exists(next));
  const std::vector<std::uint8_t> before = store->Serialize();
  store.reset();
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", options, nullptr, &recovery);
  EXPECT_EQ(recovery.snapshot_entries + recovery.replayed_adds, 1551u);
  EXPECT_EQ(reopened->Serialize(), before);
  std::cout << during << " of 50 adds acknowledged during the snapshot write\n";
}

// The compaction thread's snapshot writes keep to the configured byte rate,
// in pieces, at a lowered priority, and the snapshot is the same database.
TEST_F(PlaceStoreTest, BackgroundSnapshotsKeepToTheirByteRate) {
  CompactionOptions compaction;
  compaction.write_piece_bytes = 64 << 10;
  compaction.max_bytes_per_second = 1 << 20;
  auto resources = std::make_shared<StoreResources>(LogResourcesOptions{}, compaction);
  PlaceStoreOptions options;
  options.compact_log_bytes = std::uint64_t{1} << 40;  // Only the compaction below.
  auto store = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1, options, resources);
  const std::string geometry(24 << 10, 'g');  // About 2.5 MB of snapshot in all.
  for (std::uint32_t i = 0; i < 100; ++i) store->Add(Vector(i), {}, geometry);
  const auto start = std::chrono::steady_clock::now();
  store->CompactInBackground();
  resources->WaitIdle();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(store->compaction_error(), "");
  ASSERT_EQ(store->compactions(), 1u);
  ASSERT_GT(store->snapshot_bytes(), 2u << 20);
  // Its first MiB is due at once, every later one a second after the last.
  const double least = static_cast<double>(store->snapshot_bytes() - (1u << 20)) / (1u << 20);
  EXPECT_GE(seconds, least) << store->snapshot_bytes() << " bytes";
#ifdef __linux__
  EXPECT_NE(resources->priority().find("nice"), std::string::npos) << resources->priority();
#endif
  const std::vector<std::uint8_t> before = store->Serialize();
  store->Close();
  store.reset();
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", options, resources, &recovery);
  EXPECT_EQ(recovery.snapshot_entries, 100u);
  EXPECT_EQ(recovery.replayed_adds, 0u);
  EXPECT_EQ(reopened->Serialize(), before);

  CompactionOptions bad;
  bad.write_piece_bytes = 100;
  EXPECT_EQ(testing::ErrorCodeOf([&] { bad.Check(); }), ErrorCode::kInvalidArgument);
  bad = {};
  bad.max_bytes_per_second = 1000;
  EXPECT_EQ(testing::ErrorCodeOf([&] { bad.Check(); }), ErrorCode::kInvalidArgument);
  bad = {};
  bad.max_yield_ms = 60'000;
  EXPECT_EQ(testing::ErrorCodeOf([&] { bad.Check(); }), ErrorCode::kInvalidArgument);
  EXPECT_NO_THROW(CompactionOptions().Check());
}

// A crash after the segment swap, before the snapshot is in place: both
// segments are replayed and folded into one snapshot at the next start.
TEST_F(PlaceStoreTest, AnInterruptedCompactionIsCompletedAtStart) {
  const auto expected = Populate(30);
  // The state a crash leaves between the swap and the snapshot's rename: the
  // old snapshot and log, and a newer segment holding later mutations.
  {
    auto store = PlaceStore::Open(dir(), "map");
    const std::vector<std::uint8_t> old_log = ReadAll(log());
    store->Add(Vector(500), {7, "late"});
    expected->Add(Vector(500), {7, "late"});
    store->Erase(3);
    expected->Erase(3);
    const std::vector<std::uint8_t> full_log = ReadAll(log());
    store.reset();
    WriteAll(log(), old_log);
    WriteAll(PlaceStore::NextLogPath(dir(), "map"),
             std::vector<std::uint8_t>(full_log.begin() + static_cast<long>(old_log.size()),
                                       full_log.end()));
  }
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
  ASSERT_TRUE(recovery.next_log.has_value());
  EXPECT_EQ(recovery.next_log->records, 2u);
  ExpectSameDatabase(*reopened, *expected);
  EXPECT_FALSE(fs::exists(PlaceStore::NextLogPath(dir(), "map")));
  EXPECT_EQ(fs::file_size(log()), 0u);
  reopened.reset();
  auto again = PlaceStore::Open(dir(), "map");
  ExpectSameDatabase(*again, *expected);
}

TEST_F(PlaceStoreTest, EveryTruncationOfTheLogRecoversAPrefix) {
  Populate(12);
  const std::vector<std::uint8_t> full = ReadAll(log());
  const std::vector<std::uint8_t> base_snapshot = ReadAll(snapshot());
  std::size_t previous_adds = 0;
  for (std::size_t cut = 0; cut <= full.size(); cut += 7) {
    WriteAll(log(), std::vector<std::uint8_t>(full.begin(), full.begin() + cut));
    WriteAll(snapshot(), base_snapshot);
    StoreRecovery recovery;
    auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
    // A prefix of the history: entries only ever appear in id order.
    const std::size_t adds = reopened->next_id();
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

TEST_F(PlaceStoreTest, ABitFlipInTheLogDropsTheTailFromThere) {
  const auto expected = Populate(10);
  std::vector<std::uint8_t> bytes = ReadAll(log());
  const std::size_t flip = bytes.size() * 2 / 3;
  bytes[flip] ^= 0x10;
  WriteAll(log(), bytes);
  StoreRecovery recovery;
  auto reopened = PlaceStore::Open(dir(), "map", {}, nullptr, &recovery);
  EXPECT_GT(recovery.log.dropped_bytes, 0u);
  EXPECT_LE(recovery.log.valid_bytes, flip);
  EXPECT_NE(recovery.log.reason.find("checksum"), std::string::npos) << recovery.log.reason;
  // What survives is exactly the mutations before the damaged record.
  EXPECT_LT(reopened->next_id(), expected->next_id());
  for (EntryId id = 0; id < reopened->next_id(); ++id) {
    EXPECT_EQ(reopened->Geometry(id), expected->Geometry(id)) << id;
  }
}

TEST_F(PlaceStoreTest, ADamagedSnapshotIsAnErrorNamingTheFile) {
  Populate(5);
  {
    auto durable = PlaceStore::Open(dir(), "map");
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
      PlaceStore::Open(dir(), "map");
      FAIL() << "a damaged snapshot was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt) << e.what();
      EXPECT_NE(std::string(e.what()).find(snapshot()), std::string::npos) << e.what();
    }
    // The damaged file is left for the operator.
    EXPECT_EQ(ReadAll(snapshot()), damaged);
  }
  EXPECT_EQ(testing::ErrorCodeOf([&] { PlaceStore::Open(dir(), "missing"); }),
            ErrorCode::kNotFound);
}

// The offset in an error "<file>: offset N: ..." and the u32 stored there.
std::uint32_t WordAtReportedOffset(const std::string& message, const std::string& file) {
  const std::string marker = file + ": offset ";
  const std::size_t at = message.find(marker);
  if (at == std::string::npos) return 0xFFFFFFFFu;
  const std::size_t offset = std::stoull(message.substr(at + marker.size()));
  const std::vector<std::uint8_t> bytes = ReadAll(file);
  if (offset + 4 > bytes.size()) return 0xFFFFFFFFu;
  std::uint32_t word;
  std::memcpy(&word, bytes.data() + offset, sizeof(word));
  return word;
}

TEST_F(PlaceStoreTest, WordIdsBeyondTheVocabularysWordsAreCorruptNamingFileOffsetAndId) {
  constexpr std::uint32_t kChecksum = 99;
  {
    auto durable = PlaceStore::Create(dir(), "map", kChecksum, ScoringType::kL1);
    durable->Add({{1, 0.5}, {10, 0.25}, {500, 0.25}});
    durable->Add({{3, 1.0}});
    durable->Compact();                    // Word 500 in the snapshot...
    durable->Add({{2, 0.5}, {700, 0.5}});  // ... and 700 in the log.
    durable->Add({{4, 1.0}});
  }
  // Within the vocabulary's words: opened, the largest word found.
  StoreRecovery recovery;
  {
    auto opened =
        PlaceStore::Open(dir(), "map", {}, nullptr, &recovery, VocabularyWords{kChecksum, 701});
    EXPECT_EQ(opened->size(), 4u);
    ASSERT_TRUE(opened->largest_stored_word().has_value());
    EXPECT_EQ(opened->largest_stored_word()->id, 700u);
    EXPECT_EQ(WordAtReportedOffset(opened->largest_stored_word()->where, log()), 700u)
        << opened->largest_stored_word()->where;
    // Adds are held to the same word count.
    EXPECT_NO_THROW(opened->Add({{700, 1.0}}));
    EXPECT_EQ(testing::ErrorCodeOf([&] {
                opened->Add({{701, 1.0}});
              }),
              ErrorCode::kInvalidArgument);
  }
  // Beyond it, in the log, then in the snapshot: kCorrupt naming the file,
  // the offset of the word and the id.
  struct Case {
    std::uint32_t words;
    std::string file;
    std::uint32_t id;
  };
  for (const Case& c : {Case{700, log(), 700}, Case{500, snapshot(), 500}}) {
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf(
                  [&] {
                    PlaceStore::Open(dir(), "map", {}, nullptr, nullptr,
                                     VocabularyWords{kChecksum, c.words});
                  },
                  &message),
              ErrorCode::kCorrupt)
        << c.words;
    EXPECT_NE(message.find("word id " + std::to_string(c.id) + " beyond the " +
                           std::to_string(c.words) + " words of vocabulary 00000063"),
              std::string::npos)
        << message;
    EXPECT_EQ(WordAtReportedOffset(message, c.file), c.id) << message;
  }
  // Another vocabulary's word count does not apply to this database.
  EXPECT_NO_THROW(
      PlaceStore::Open(dir(), "map", {}, nullptr, nullptr, VocabularyWords{kChecksum + 1, 5}));
}

TEST_F(PlaceStoreTest, CreateRefusesAnExistingDatabaseAndReplacesAnOrphanLog) {
  Populate(4);
  EXPECT_EQ(testing::ErrorCodeOf([&] { PlaceStore::Create(dir(), "map", 99, ScoringType::kL1); }),
            ErrorCode::kAlreadyExists);
  // A drop interrupted after the snapshot went leaves the log alone.
  fs::remove(snapshot());
  auto fresh = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1);
  EXPECT_EQ(fresh->size(), 0u);
  fresh.reset();
  auto reopened = PlaceStore::Open(dir(), "map");
  EXPECT_EQ(reopened->size(), 0u);
  PlaceStore::Remove(dir(), "map");
  EXPECT_FALSE(fs::exists(snapshot()));
  EXPECT_FALSE(fs::exists(log()));
}

TEST_F(PlaceStoreTest, AFullDiskRefusesTheWriteAndKeepsTheDatabase) {
  auto durable = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable;
  database->Add(Vector(1));
  durable->Compact();
  durable.reset();
  database.reset();
  // Writes to /dev/full fail with ENOSPC, as on a full disk.
  fs::remove(log());
  fs::create_symlink("/dev/full", log());
  auto full = PlaceStore::Open(dir(), "map");
  auto on_full_disk = full;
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

TEST_F(PlaceStoreTest, AnUnwritableDirectoryIsAClearError) {
  const std::string file = (dir_.path() / "not-a-directory").string();
  WriteAll(file, {1, 2, 3});
  try {
    PlaceStore::Create(file, "map", 99, ScoringType::kL1);
    FAIL() << "created a database inside a file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
  }
}

TEST_F(PlaceStoreTest, ADroppedDatabaseRefusesWrites) {
  auto durable = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable;
  durable->Close();
  EXPECT_EQ(testing::ErrorCodeOf([&] { database->Add(Vector(1)); }), ErrorCode::kNotFound);
  EXPECT_EQ(database->size(), 0u);
}

TEST_F(PlaceStoreTest, ConcurrentWritersUnderGroupCommitAreAllDurable) {
  auto durable = PlaceStore::Create(dir(), "map", 99, ScoringType::kL1);
  auto database = durable;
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
  auto reopened = PlaceStore::Open(dir(), "map");
  EXPECT_EQ(reopened->size(), 200u);
  EXPECT_EQ(reopened->Serialize(), before);
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

TEST(PlaceStoreDeferred, CommitCallbacksComeOnceDurableAndTheWritesStay) {
  testing::TempDir dir;
  std::atomic<int> committed{0};
  std::atomic<int> failed{0};
  std::vector<std::uint8_t> before;
  {
    auto durable = PlaceStore::Create(dir.path().string(), "map", 99, ScoringType::kL1);
    auto database = durable;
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
  // Acknowledgements come from the sync thread, the last ones maybe after the
  // store is gone.
  for (int wait = 0; wait < 500 && committed.load() + failed.load() < 201; ++wait) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(committed.load(), 201);
  EXPECT_EQ(failed.load(), 0);
  auto reopened = PlaceStore::Open(dir.path().string(), "map");
  EXPECT_EQ(reopened->Serialize(), before);
  EXPECT_EQ(reopened->size(), 199u);
}

}  // namespace
}  // namespace hbrb
