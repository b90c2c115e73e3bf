#include "hbrb/place/record_log.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

std::vector<std::string> Replay(const std::string& path, RecoveryReport* report,
                                SyncPolicy sync = SyncPolicy::kNone) {
  std::vector<std::string> records;
  RecordLogOptions options;
  options.sync = sync;
  RecordLog::Open(
      path, options, [&](std::string_view r) { records.emplace_back(r); }, report);
  return records;
}

std::string Payload(int i) { return "record-" + std::to_string(i) + std::string(i % 17, 'x'); }

TEST(RecordLogTest, RecordsSurviveReopening) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  {
    RecoveryReport report;
    auto log = RecordLog::Open(
        path, {}, [](std::string_view) { FAIL(); }, &report);
    EXPECT_EQ(report.records, 0u);
    for (int i = 0; i < 50; ++i) log->AppendDurable(Payload(i));
    log->Append("");  // An empty record is a record too.
    log->WaitDurable(51);
  }
  RecoveryReport report;
  const std::vector<std::string> records = Replay(path, &report);
  ASSERT_EQ(records.size(), 51u);
  for (int i = 0; i < 50; ++i) EXPECT_EQ(records[i], Payload(i));
  EXPECT_EQ(records[50], "");
  EXPECT_EQ(report.dropped_bytes, 0u);
  EXPECT_TRUE(report.reason.empty());
}

TEST(RecordLogTest, TornTailAtEveryOffsetIsDroppedAndReported) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  {
    auto log = RecordLog::Open(
        path, {}, [](std::string_view) {}, nullptr);
    for (int i = 0; i < 5; ++i) log->AppendDurable(Payload(i));
  }
  const auto full_size = std::filesystem::file_size(path);
  std::vector<char> full(full_size);
  std::ifstream(path, std::ios::binary).read(full.data(), static_cast<std::streamsize>(full_size));
  const std::size_t last_record = full_size - 8 - Payload(4).size();
  for (std::size_t cut = last_record + 1; cut < full_size; ++cut) {
    std::ofstream(path, std::ios::binary | std::ios::trunc)
        .write(full.data(), static_cast<std::streamsize>(cut));
    RecoveryReport report;
    const std::vector<std::string> records = Replay(path, &report);
    ASSERT_EQ(records.size(), 4u) << "cut at " << cut;
    EXPECT_EQ(report.dropped_bytes, cut - last_record);
    EXPECT_FALSE(report.reason.empty());
    EXPECT_EQ(std::filesystem::file_size(path), last_record) << "the tail was truncated away";
    // The dropped bytes are kept aside, as they were.
    ASSERT_EQ(report.saved_tail_path, path + ".dropped-at-" + std::to_string(last_record));
    std::vector<char> saved(cut - last_record);
    std::ifstream(report.saved_tail_path, std::ios::binary)
        .read(saved.data(), static_cast<std::streamsize>(saved.size()));
    EXPECT_TRUE(std::equal(saved.begin(), saved.end(), full.begin() + last_record));
    EXPECT_EQ(std::filesystem::file_size(report.saved_tail_path), cut - last_record);
  }
  // The log accepts appends after recovery, and they survive.
  {
    auto log = RecordLog::Open(
        path, {}, [](std::string_view) {}, nullptr);
    log->AppendDurable("after recovery");
  }
  RecoveryReport report;
  const std::vector<std::string> records = Replay(path, &report);
  ASSERT_EQ(records.size(), 5u);
  EXPECT_EQ(records.back(), "after recovery");
}

TEST(RecordLogTest, FlippedBitEndsTheLogAtThatRecord) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  {
    auto log = RecordLog::Open(
        path, {}, [](std::string_view) {}, nullptr);
    for (int i = 0; i < 10; ++i) log->AppendDurable(Payload(i));
  }
  std::size_t offset = 0;
  for (int i = 0; i < 6; ++i) offset += 8 + Payload(i).size();
  {
    std::fstream file(path, std::ios::binary | std::ios::in | std::ios::out);
    file.seekg(static_cast<std::streamoff>(offset + 9));
    char c;
    file.read(&c, 1);
    c ^= 0x04;
    file.seekp(static_cast<std::streamoff>(offset + 9));
    file.write(&c, 1);
  }
  RecoveryReport report;
  const std::vector<std::string> records = Replay(path, &report);
  EXPECT_EQ(records.size(), 6u);
  EXPECT_NE(report.reason.find("checksum"), std::string::npos) << report.reason;
  EXPECT_NE(report.reason.find(std::to_string(offset)), std::string::npos) << report.reason;
}

TEST(RecordLogTest, ConcurrentGroupCommitKeepsEveryRecordOnce) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  {
    auto log = RecordLog::Open(
        path, {}, [](std::string_view) {}, nullptr);
    std::vector<std::thread> threads;
    for (int t = 0; t < 8; ++t) {
      threads.emplace_back([&, t] {
        for (int i = 0; i < 100; ++i) log->AppendDurable(std::to_string(t * 1000 + i));
      });
    }
    for (std::thread& thread : threads) thread.join();
  }
  RecoveryReport report;
  const std::vector<std::string> records = Replay(path, &report);
  ASSERT_EQ(records.size(), 800u);
  EXPECT_EQ(std::set<std::string>(records.begin(), records.end()).size(), 800u);
}

TEST(RecordLogTest, AcknowledgedRecordsSurviveSigkill) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  std::mt19937 rng(42);
  int acknowledged_total = 0;
  for (int round = 0; round < 4; ++round) {
    int pipe_fds[2];
    ASSERT_EQ(::pipe(pipe_fds), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(pipe_fds[0]);
      std::size_t existing = 0;
      auto log = RecordLog::Open(
          path, {}, [&](std::string_view) { ++existing; }, nullptr);
      for (int i = 0;; ++i) {
        const std::string payload = std::to_string(round) + ":" + std::to_string(i);
        log->AppendDurable(payload);
        // Acknowledge only after the record is durable.
        if (::write(pipe_fds[1], &i, sizeof(i)) != sizeof(i)) ::_exit(2);
      }
    }
    ::close(pipe_fds[1]);
    std::this_thread::sleep_for(std::chrono::milliseconds(20 + rng() % 80));
    ::kill(child, SIGKILL);
    ::waitpid(child, nullptr, 0);
    int acknowledged = 0, value;
    while (::read(pipe_fds[0], &value, sizeof(value)) == sizeof(value)) acknowledged = value + 1;
    ::close(pipe_fds[0]);
    RecoveryReport report;
    const std::vector<std::string> records = Replay(path, &report);
    std::set<std::string> unique(records.begin(), records.end());
    EXPECT_EQ(unique.size(), records.size()) << "a record appears twice";
    for (int i = 0; i < acknowledged; ++i) {
      EXPECT_TRUE(unique.count(std::to_string(round) + ":" + std::to_string(i)))
          << "acknowledged record " << round << ":" << i << " lost";
    }
    acknowledged_total += acknowledged;
  }
  EXPECT_GT(acknowledged_total, 0);
}

TEST(RecordLogTest, OversizedRecordAndUnwritablePathAreClearErrors) {
  testing::TempDir dir;
  RecordLogOptions options;
  options.max_record_bytes = 16;
  auto log =
      RecordLog::Open((dir.path() / "log").string(), options, [](std::string_view) {}, nullptr);
  try {
    log->Append(std::string(17, 'a'));
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kResourceExhausted);
  }
  log->AppendDurable("fits");
  const std::string missing = (dir.path() / "no" / "such" / "log").string();
  try {
    RecordLog::Open(
        missing, {}, [](std::string_view) {}, nullptr);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kIo);
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
}

TEST(RecordLogTest, ManyLogsShareACappedSetOfOpenFiles) {
  testing::TempDir dir;
  LogResourcesOptions options;
  options.max_open_files = 4;
  auto resources = std::make_shared<LogResources>(options);
  std::vector<std::shared_ptr<RecordLog>> logs;
  for (int i = 0; i < 40; ++i) {
    logs.push_back(RecordLog::Open((dir.path() / ("log" + std::to_string(i))).string(), {},
                                   [](std::string_view) {}, nullptr, resources));
    EXPECT_LE(resources->open_files(), 4u);
  }
  // Written round after round, each log reopened as it is needed again; the
  // deferred acknowledgements all come.
  std::atomic<int> acknowledged{0};
  for (int round = 0; round < 3; ++round) {
    for (int i = 0; i < 40; ++i) {
      const std::string record = std::to_string(round) + ":" + std::to_string(i);
      if (i % 2 == 0) {
        logs[i]->AppendDurable(record);
      } else {
        logs[i]->WhenDurable(logs[i]->Append(record), [&](std::exception_ptr failure) {
          if (!failure) acknowledged.fetch_add(1);
        });
      }
    }
  }
  for (int wait = 0; wait < 500 && acknowledged.load() < 60; ++wait) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(acknowledged.load(), 60);
  for (int wait = 0; wait < 500 && resources->open_files() > 4; ++wait) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_LE(resources->open_files(), 4u);
  logs.clear();
  EXPECT_EQ(resources->open_files(), 0u);
  for (int i = 0; i < 40; ++i) {
    RecoveryReport report;
    const std::vector<std::string> records =
        Replay((dir.path() / ("log" + std::to_string(i))).string(), &report);
    ASSERT_EQ(records.size(), 3u) << i;
    EXPECT_EQ(records[2], "2:" + std::to_string(i));
  }
}

TEST(RecordLogTest, RenameKeepsAppendingToTheRenamedFile) {
  testing::TempDir dir;
  const std::string first = (dir.path() / "first").string();
  const std::string second = (dir.path() / "second").string();
  {
    auto log = RecordLog::Open(
        first, {}, [](std::string_view) {}, nullptr);
    log->AppendDurable("a");
    log->RenameTo(second);
    EXPECT_EQ(log->path(), second);
    log->AppendDurable("b");
  }
  EXPECT_FALSE(std::filesystem::exists(first));
  RecoveryReport report;
  EXPECT_EQ(Replay(second, &report), (std::vector<std::string>{"a", "b"}));
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

TEST(RecordLogTest, WhenDurableCallsBackForEveryRecordWithoutBlocking) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "log").string();
  std::atomic<int> durable{0};
  std::atomic<int> failed{0};
  {
    RecordLogOptions options;
    options.sync = SyncPolicy::kGroupCommit;
    auto log = RecordLog::Open(
        path, options, [](std::string_view) {}, nullptr);
    std::vector<std::thread> writers;
    for (int t = 0; t < 4; ++t) {
      writers.emplace_back([&, t] {
        for (int i = 0; i < 100; ++i) {
          const std::uint64_t sequence = log->Append(Payload(t * 100 + i));
          log->WhenDurable(sequence, [&](std::exception_ptr failure) {
            (failure ? failed : durable).fetch_add(1);
          });
        }
      });
    }
    for (auto& writer : writers) writer.join();
    // A sync thread holds the log until what is waiting is delivered.
  }
  for (int wait = 0; wait < 500 && durable.load() + failed.load() < 400; ++wait) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(durable.load(), 400);
  EXPECT_EQ(failed.load(), 0);
  RecoveryReport report;
  EXPECT_EQ(Replay(path, &report).size(), 400u);
  // Already durable: at once, on the caller's thread.
  auto log = RecordLog::Open(
      path, {}, [](std::string_view) {}, nullptr);
  const std::uint64_t sequence = log->AppendDurable("one more");
  bool called = false;
  log->WhenDurable(sequence, [&](std::exception_ptr failure) { called = !failure; });
  EXPECT_TRUE(called);
}

}  // namespace
}  // namespace hbrb
