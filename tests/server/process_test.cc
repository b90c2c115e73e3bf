// The real executables: hbrb_server started as a process on a free port, and
// hbrb_client's commands and exit codes against it.
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "child_process.h"
#include "hbrb/client/client.h"
#include "hbrb/eval/loop_eval.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/place_store.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/files.h"
#include "test_support.h"

namespace hbrb {
namespace {

std::string ServerBinary() { return (testing::BinaryDir() / "bin" / "hbrb_server").string(); }
std::string ClientBinary() { return (testing::BinaryDir() / "bin" / "hbrb_client").string(); }

// A child process whose stdout and stderr are read through one pipe.
using Process = testing::ChildProcess;

// Runs a command to completion; returns its exit code and output.
std::pair<int, std::string> RunCommand(std::vector<std::string> args) {
  testing::CommandResult result = testing::RunCommand(std::move(args));
  return {result.exit_code, std::move(result.output)};
}

// hbrb_server on a free port; "--log-level", "debug" unless `extra` sets it.
using testing::ServerChild;
std::vector<std::string> Debug() { return {"--log-level", "debug"}; }

class ProcessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = Vocabulary::FromSpec(testing::RandomTreeSpec(8, 3, 5), "random");
    vocab_path_ = (dir_.path() / "vocab.hbrb").string();
    SaveVocabulary(*vocabulary_, vocab_path_, VocabularyFormat::kNative);
    // Noise has corners everywhere: ORB finds its full quota in it.
    for (int i = 0; i < 3; ++i) {
      cv::Mat image(240, 320, CV_8UC1);
      cv::randu(image, 0, 255);
      const std::string path = (dir_.path() / ("frame" + std::to_string(i) + ".png")).string();
      cv::imwrite(path, image);
      images_.push_back(path);
    }
  }
  testing::TempDir dir_;
  VocabularyPtr vocabulary_;
  std::string vocab_path_;
  std::vector<std::string> images_;
};

TEST_F(ProcessTest, HelpAndStartupErrors) {
  auto [help_code, help] = RunCommand({ServerBinary(), "--help"});
  EXPECT_EQ(help_code, 0);
  EXPECT_NE(help.find("--vocab"), std::string::npos);
  EXPECT_NE(help.find("--tls-client-ca"), std::string::npos);

  auto [missing_code, missing] = RunCommand({ServerBinary()});
  EXPECT_EQ(missing_code, 2);
  EXPECT_NE(missing.find("--vocab"), std::string::npos);

  const std::string bad = (dir_.path() / "bad.bin").string();
  std::ofstream(bad) << "this is not a vocabulary";
  auto [bad_code, bad_output] =
      RunCommand({ServerBinary(), "--vocab", bad, "--listen", "127.0.0.1:0"});
  EXPECT_EQ(bad_code, 1);
  EXPECT_NE(bad_output.find(bad), std::string::npos);

  auto [nofile_code, nofile] = RunCommand({ServerBinary(), "--vocab", bad + ".absent"});
  EXPECT_EQ(nofile_code, 1);

  auto [client_help_code, client_help] = RunCommand({ClientBinary(), "--help"});
  EXPECT_EQ(client_help_code, 0);
  EXPECT_NE(client_help.find("loops"), std::string::npos);
  EXPECT_EQ(RunCommand({ClientBinary(), "frobnicate"}).first, 2);
}

TEST_F(ProcessTest, ClientCommandsAndDatabasesSurviveARestart) {
  const std::string data_dir = (dir_.path() / "data").string();
  ServerChild server(vocab_path_, data_dir, Debug());
  ASSERT_TRUE(server.started());
  const std::string address = server.address();
  auto client = [&](std::vector<std::string> args) {
    args.insert(args.begin(), {ClientBinary(), "--server", address});
    return RunCommand(args);
  };
  auto [info_code, info] = client({"info"});
  EXPECT_EQ(info_code, 0);
  char checksum[16];
  std::snprintf(checksum, sizeof(checksum), "%08x", vocabulary_->checksum());
  EXPECT_NE(info.find(checksum), std::string::npos);
  EXPECT_EQ(client({"health"}).first, 0);
  // The expected vocabulary: the served one passes; another is refused by
  // the server (exit 1), naming both, and nothing is created.
  EXPECT_EQ(client({"--expect-vocabulary", checksum, "transform", images_[0]}).first, 0);
  auto [expect_code, expect] =
      client({"--expect-vocabulary", "0000000f", "db", "create", "never-created"});
  EXPECT_EQ(expect_code, 1) << expect;
  EXPECT_NE(expect.find(std::string("serves vocabulary ") + checksum), std::string::npos) << expect;
  EXPECT_EQ(client({"db", "info", "never-created"}).first, 1);

  auto [transform_code, transform] = client({"transform", images_[0]});
  EXPECT_EQ(transform_code, 0);
  EXPECT_NE(transform.find(" descriptors, "), std::string::npos) << transform;

  EXPECT_EQ(client({"db", "create", "map"}).first, 0);
  auto [add_code, added] = client({"db", "add", "map", images_[0], images_[1], images_[2]});
  EXPECT_EQ(add_code, 0);
  EXPECT_EQ(added, "0\n1\n2\n");
  EXPECT_EQ(client({"db", "info", "map"}).second, "3\n");
  auto [query_code, query] = client({"db", "query", "map", images_[1], "--top", "1"});
  EXPECT_EQ(query_code, 0);
  EXPECT_EQ(query.rfind("1  1  ", 0), 0u) << query;
  EXPECT_EQ(client({"db", "create", "map"}).first, 1);
  EXPECT_EQ(client({"db", "query", "absent", images_[0]}).first, 1);
  EXPECT_EQ(client({"transform", images_[0] + ".absent"}).first, 5);
  EXPECT_EQ(RunCommand({ClientBinary(), "--server", "127.0.0.1:1", "--deadline-ms", "2000", "info"})
                .first,
            3);

  EXPECT_EQ(server.Stop(), 0);

  ServerChild restarted(vocab_path_, data_dir, Debug());
  ASSERT_TRUE(restarted.started());
  client::ClientOptions options;
  options.server = restarted.address();
  client::Client again(options);
  EXPECT_EQ(again.GetDatabase("map").entries, 3u);
  EXPECT_EQ(again.GetDatabase("map").next_entry_id, 3u);
  EXPECT_EQ(restarted.Stop(), 0);
}

// A distinct vector per entry tag, within the test vocabulary's words.
BowVector TaggedVector(std::uint32_t tag, std::uint32_t num_words) {
  std::mt19937 random(tag * 2654435761u + 1);
  std::uniform_int_distribution<WordId> word(0, num_words - 1);
  std::vector<WordId> ids;
  for (int i = 0; i < 60; ++i) ids.push_back(word(random));
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  BowVector bow;
  for (WordId id : ids) bow.push_back({id, 1.0 / static_cast<double>(ids.size())});
  return bow;
}

TEST_F(ProcessTest, AcknowledgedWritesSurviveSigkill) {
  const std::string data_dir = (dir_.path() / "data").string();
  const auto num_words = static_cast<std::uint32_t>(vocabulary_->num_words());
  std::mutex mutex;                               // Guards the three below.
  std::map<EntryId, std::uint32_t> acknowledged;  // Entry id -> tag of each acknowledged add.
  std::set<EntryId> erased;                       // Acknowledged erases.
  std::set<EntryId> erase_attempted;              // Erases sent (acknowledged or not).
  std::atomic<std::uint32_t> next_tag{0};
  std::mt19937 rng(7);
  constexpr int kRounds = 4;
  constexpr int kWriters = 3;
  for (int round = 0; round < kRounds; ++round) {
    // Odd rounds compact every few dozen adds: kills land in compactions too.
    const std::vector<std::string> compaction =
        round % 2 ? std::vector<std::string>{"--compact-mb", "0.04"} : std::vector<std::string>{};
    // The servers of the round and what the test was doing: a call that
    // fails names them, with what the servers wrote.
    std::optional<ServerChild> server;
    std::optional<ServerChild> restarted;
    std::string phase = "start";
    // The writers' state outlives the try block, so that the writers can be
    // stopped and joined when a call of the test fails.
    std::atomic<bool> stop{false};
    std::atomic<bool> pause_erases{false};
    std::mutex erase_mutex;  // Held by an erase in flight.
    client::ClientOptions options;
    std::vector<std::thread> writers;
    try {
      server.emplace(vocab_path_, data_dir, compaction);
      ASSERT_TRUE(server->started()) << server->process().RestOfOutput();
      options.server = server->address();
      options.deadline = std::chrono::milliseconds(5000);
      client::Client client(options);
      if (round == 0) {
        phase = "create";
        client.CreateDatabase("map");
      } else {
        phase = "check after the restart";
        // Every acknowledged entry is back, exactly once; the database may also
        // hold adds that reached the log just before a kill, unacknowledged.
        const DatabaseInfo info = client.GetDatabase("map");
        const std::size_t live = acknowledged.size() - erased.size();
        const std::size_t pending_erases = erase_attempted.size() - erased.size();
        EXPECT_GE(info.entries + pending_erases, live);
        EXPECT_LE(info.entries, live + static_cast<std::size_t>(kWriters * round));
        for (const auto& [id, tag] : acknowledged) {
          DatabaseQueryOptions query;
          query.max_results = 3;
          const std::vector<client::QueryHit> hits =
              client.Query("map", TaggedVector(tag, num_words), query, true);
          if (erased.count(id) != 0) {
            for (const auto& hit : hits) EXPECT_NE(hit.entry, id) << "erased entry " << id;
            continue;
          }
          if (erase_attempted.count(id) != 0) continue;  // Either outcome is right.
          ASSERT_FALSE(hits.empty()) << "entry " << id << " lost";
          EXPECT_EQ(hits[0].entry, id) << "entry " << id << " lost";
          EXPECT_EQ(hits[0].metadata, "tag-" + std::to_string(tag));
          if (hits.size() > 1) {
            EXPECT_LT(hits[1].score, hits[0].score) << "entry " << id << " twice";
          }
        }
      }

      for (int w = 0; w < kWriters; ++w) {
        writers.emplace_back([&, w] {
          client::Client writer(options);
          for (int i = 0; !stop; ++i) {
            try {
              if (w == 0 && i % 7 == 6 && !pause_erases) {
                std::lock_guard in_flight(erase_mutex);
                EntryId victim = 0;
                {
                  std::lock_guard lock(mutex);
                  if (acknowledged.empty()) continue;
                  victim = acknowledged.rbegin()->first;
                  if (!erase_attempted.insert(victim).second) continue;
                }
                writer.EraseEntry("map", victim);
                std::lock_guard lock(mutex);
                erased.insert(victim);
                continue;
              }
              const std::uint32_t tag = next_tag++;
              const EntryId id =
                  writer.AddEntry("map", TaggedVector(tag, num_words),
                                  EntryMetadata{1.0 * tag, "tag-" + std::to_string(tag)});
              std::lock_guard lock(mutex);
              EXPECT_TRUE(acknowledged.emplace(id, tag).second) << "id " << id << " given twice";
            } catch (const Error&) {
              return;  // The server went away mid-call: that write was not acknowledged.
            }
          }
        });
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(150 + rng() % 250));
      // Reference answers, over entries whose fate is settled: every id up to
      // the highest acknowledged one is durable (the log is written in id
      // order), and no erase is in flight.
      pause_erases = true;
      phase = "reference queries";
      std::vector<std::pair<BowVector, std::vector<client::QueryHit>>> reference;
      EntryId horizon = 0;
      {
        std::lock_guard no_erase(erase_mutex);
        {
          std::lock_guard lock(mutex);
          horizon = acknowledged.empty() ? 0 : acknowledged.rbegin()->first + 1;
        }
        for (std::uint32_t q = 0; q < 5; ++q) {
          DatabaseQueryOptions query;
          query.max_results = 10;
          query.max_id = horizon;
          BowVector probe =
              TaggedVector(1000000 + q + 10 * static_cast<std::uint32_t>(round), num_words);
          reference.emplace_back(probe, client.Query("map", probe, query, true));
        }
      }
      // Kill at a random moment while the adds go on.
      std::this_thread::sleep_for(std::chrono::milliseconds(rng() % 100));
      phase = "kill";
      server->process().Signal(SIGKILL);
      EXPECT_EQ(server->process().Wait(), 128 + SIGKILL);
      stop = true;
      for (auto& writer : writers) writer.join();

      phase = "restart";
      restarted.emplace(vocab_path_, data_dir, compaction);
      ASSERT_TRUE(restarted->started()) << restarted->process().RestOfOutput();
      EXPECT_NE(restarted->process().log().find("database 'map' recovered"), std::string::npos)
          << restarted->process().log();
      for (const auto& file : std::filesystem::directory_iterator(data_dir)) {
        EXPECT_EQ(file.path().string().find(".tmp."), std::string::npos)
            << "an interrupted snapshot was left behind: " << file.path();
      }
      client::ClientOptions again_options = options;
      again_options.server = restarted->address();
      phase = "reference queries after the restart";
      client::Client again(again_options);
      for (const auto& [probe, before] : reference) {
        DatabaseQueryOptions query;
        query.max_results = 10;
        query.max_id = horizon;
        const std::vector<client::QueryHit> after = again.Query("map", probe, query, true);
        ASSERT_EQ(after.size(), before.size());
        for (std::size_t i = 0; i < after.size(); ++i) {
          EXPECT_EQ(after[i].entry, before[i].entry);
          EXPECT_EQ(after[i].score, before[i].score);
          EXPECT_EQ(after[i].metadata, before[i].metadata);
        }
      }
      restarted->process().Signal(SIGKILL);
      restarted->process().Wait();
    } catch (const Error& e) {
      stop = true;
      for (auto& writer : writers) {
        if (writer.joinable()) writer.join();
      }
      std::string logs;
      for (auto* process : {&server, &restarted}) {
        if (!process->has_value()) continue;
        (*process)->process().Signal(SIGKILL);
        (*process)->process().Wait();
        const std::string log = (*process)->process().RestOfOutput();
        logs += "\n--- " + (*process)->address() + ":\n" +
                log.substr(log.size() > 6000 ? log.size() - 6000 : 0);
      }
      FAIL() << "round " << round << ", " << phase << ": " << e.what() << logs;
    }
  }
  EXPECT_GT(acknowledged.size(), 20u) << "too few writes got through to test anything";
  std::cout << acknowledged.size() << " adds and " << erased.size() << " erases acknowledged over "
            << kRounds << " kills\n";
}

// What `hbrb_client loops` should print for these options: one line start
// per verified loop, and the summary line.
std::pair<std::vector<std::string>, std::string> ExpectedLoopsOutput(
    const VocabularyPtr& vocabulary, const std::vector<std::string>& paths,
    const std::vector<Frame>& frames, const LoopDetectorOptions& options) {
  LoopDetector detector(vocabulary, options);
  std::vector<std::string> loops;
  std::map<LoopStatus, std::size_t> statuses;
  const auto name = [&](std::size_t i) {
    return std::filesystem::path(paths[i]).filename().string();
  };
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const LoopResult result = detector.Detect(frames[i], true);
    ++statuses[result.status];
    if (result.detected()) loops.push_back(name(i) + " -> " + name(result.match) + "  score ");
  }
  std::string summary =
      std::to_string(loops.size()) + " loops in " + std::to_string(frames.size()) + " frames:";
  for (LoopStatus status : {LoopStatus::kLoop, LoopStatus::kTooEarly, LoopStatus::kNoCandidate,
                            LoopStatus::kNotConsistent, LoopStatus::kFailedGeometry}) {
    summary += std::string(" ") + LoopStatusName(status) + " " + std::to_string(statuses[status]);
  }
  return {loops, summary + "\n"};
}

TEST_F(ProcessTest, LoopsCommandPrintsTheServersLoops) {
  HBRB_REQUIRE_DATA(vocabulary_path, "interop/dbow3-k10L5/vocabulary.yml.gz");
  HBRB_REQUIRE_DATA(images, "eval/rtabmap-loops/images");
  const VocabularyPtr vocabulary = LoadVocabulary(vocabulary_path.string()).vocabulary;
  const std::vector<std::string> paths = ListImages({images.string()});
  const std::vector<Frame> frames = ExtractFrames(paths, OrbOptions{}, 0);
  ServerChild server(vocabulary_path.string(), (dir_.path() / "data").string(), Debug());
  ASSERT_TRUE(server.started());
  auto loops = [&](std::vector<std::string> args) {
    args.insert(args.begin(), {ClientBinary(), "--server", server.address(), "loops", "--images",
                               images.string()});
    return RunCommand(args);
  };
  const auto check = [&](const std::pair<int, std::string>& run,
                         const LoopDetectorOptions& options) {
    EXPECT_EQ(run.first, 0) << run.second;
    const auto [expected_loops, summary] = ExpectedLoopsOutput(vocabulary, paths, frames, options);
    std::istringstream lines(run.second);
    std::vector<std::string> printed;
    for (std::string line; std::getline(lines, line);) {
      if (line.find(" -> ") != std::string::npos) printed.push_back(line);
    }
    ASSERT_EQ(printed.size(), expected_loops.size()) << run.second;
    for (std::size_t i = 0; i < printed.size(); ++i) {
      EXPECT_EQ(printed[i].rfind(expected_loops[i], 0), 0u) << printed[i];
    }
    EXPECT_NE(run.second.find(summary), std::string::npos) << run.second;
  };

  const auto defaults = loops({});
  check(defaults, LoopDetectorOptions{});
  EXPECT_NE(defaults.second.find("41.jpg -> "), std::string::npos) << defaults.second;

  LoopDetectorOptions loose;
  loose.recent_exclusion = 10;
  loose.min_normalized_score = 0.5;
  loose.temporal_consistency = 1;
  loose.max_results = 20;
  loose.verify_geometry = false;
  check(loops({"--exclude", "10", "--alpha", "0.5", "--consistency", "1", "--max-results", "20",
               "--no-geometry", "--database", "kept", "--keep"}),
        loose);
  LoopDetectorOptions strict;
  strict.geometry.min_inliers = 100;
  check(loops({"--min-inliers", "100"}), strict);

  // --keep left the named database with every frame; the others are gone.
  client::ClientOptions options;
  options.server = server.address();
  client::Client client(options);
  const std::vector<DatabaseInfo> databases = client.ListDatabases();
  ASSERT_EQ(databases.size(), 1u);
  EXPECT_EQ(databases[0].name, "kept");
  EXPECT_EQ(databases[0].entries, frames.size());
  EXPECT_EQ(loops({"--consistency", "0"}).first, 1);
  EXPECT_EQ(server.Stop(), 0);
}

// The command lines (CLI11): help, version, misspelt flags with a suggestion,
// ranges, and the checks made before any connection or work.
TEST_F(ProcessTest, CommandLinesAreChecked) {
  for (const auto& [binary, name] :
       {std::pair{ServerBinary(), "hbrb_server"}, std::pair{ClientBinary(), "hbrb_client"}}) {
    for (const char* flag : {"-h", "--help"}) {
      auto [code, help] = RunCommand({binary, flag});
      EXPECT_EQ(code, 0) << name << " " << flag;
      EXPECT_EQ(help.rfind(std::string("usage: ") + name, 0), 0u) << help;
    }
    auto [code, version] = RunCommand({binary, "--version"});
    EXPECT_EQ(code, 0) << name;
    EXPECT_EQ(version, std::string(name) + " " + HBRB_VERSION + "\n");
  }
  auto [sub_help_code, sub_help] = RunCommand({ClientBinary(), "db", "query", "--help"});
  EXPECT_EQ(sub_help_code, 0);
  EXPECT_NE(sub_help.find("--min-score"), std::string::npos) << sub_help;

  const auto refused = [](std::vector<std::string> args, const std::string& expected) {
    auto [code, output] = RunCommand(args);
    EXPECT_EQ(code, 2) << args[1] << " ...: " << output;
    EXPECT_NE(output.find(expected), std::string::npos) << output;
  };
  // Misspelt flags and commands.
  refused({ServerBinary(), "--vocab", vocab_path_, "--listne", "127.0.0.1:0"},
          "did you mean '--listen'");
  refused(
      {ClientBinary(), "--server", "127.0.0.1:1", "db", "query", "map", images_[0], "--topp", "2"},
      "did you mean '--top'");
  refused({ClientBinary(), "infoo"}, "did you mean 'info'");
  refused({ClientBinary(), "--servr=127.0.0.1:1", "info"}, "did you mean '--server'");
  // Ranges and values.
  refused({ServerBinary(), "--vocab", vocab_path_, "--threads", "0"}, "--threads");
  refused({ServerBinary(), "--vocab", vocab_path_, "--max-message-mb", "4096"}, "--max-message-mb");
  refused({ServerBinary(), "--vocab", vocab_path_, "--max-message-mb", "600"},
          "--max-transport-memory-mb 1024 must be at least twice --max-message-mb 600");
  refused({ServerBinary(), "--vocab", vocab_path_, "--compact-mb", "-1"}, "--compact-mb");
  refused({ServerBinary(), "--vocab", vocab_path_, "--sync", "sometimes"}, "--sync");
  refused({ServerBinary(), "--vocab", vocab_path_, "--tls-key", "key.pem"}, "--tls-cert");
  refused({ServerBinary(), "--vocab", vocab_path_, "--train-queue", "99999999999999999999999"},
          "--train-queue");
  refused({ClientBinary(), "--deadline-ms", "0", "info"}, "--deadline-ms");
  refused({ClientBinary(), "--max-attempts", "6", "info"}, "--max-attempts");
  refused({ClientBinary(), "--retry-backoff-ms", "60001", "info"}, "--retry-backoff-ms");
  refused({ClientBinary(), "--max-reconnect-backoff-ms", "0", "info"},
          "--max-reconnect-backoff-ms");
  refused({ClientBinary(), "--server", "replica-a:1,replica-b:1", "info"}, "not an IP address");
  refused({ClientBinary(), "--expect-vocabulary", "xyz", "info"}, "8 hex digits");
  refused({ClientBinary(), "train", "--images", dir_.path().string(), "--k", "1"}, "--k");
  refused({ClientBinary(), "train", "--images", dir_.path().string(), "--seed", "-1"}, "--seed");
  refused({ClientBinary(), "db", "erase", "map", "1x"}, "ID");
  // Output files are checked before any connection (the server address is
  // unreachable: connecting would give 3) and any extraction.
  refused({ClientBinary(), "--server", "127.0.0.1:1", "download", "--out", "served.vocab"},
          ".hbrb native");
  refused({ClientBinary(), "--server", "127.0.0.1:1", "train", "--images", dir_.path().string(),
           "--out", "/nonexistent/dir/v.hbrb"},
          "/nonexistent/dir");
}

TEST_F(ProcessTest, ConfigFileGlobalOptionsAnywhereAndTokenFromTheEnvironment) {
  const std::string tokens = (dir_.path() / "tokens").string();
  std::ofstream(tokens) << "reader-token read\nadmin-token admin\n";
  const std::string config = (dir_.path() / "server.toml").string();
  std::ofstream(config) << "# hbrb_server options\n"
                        << "vocab = \"" << vocab_path_ << "\"\n"
                        << "listen = \"127.0.0.1:0\"\n"
                        << "data-dir = \"" << (dir_.path() / "data").string() << "\"\n"
                        << "log-level = \"info\"\n"
                        << "sync = \"none\"\n"
                        << "tokens = \"" << tokens << "\"\n";
  Process server({ServerBinary(), "--config", config});
  const std::string port = server.ReadUntil("(port ", ")");
  ASSERT_FALSE(port.empty()) << server.RestOfOutput();
  EXPECT_NE(server.log().find("tokens required"), std::string::npos) << server.log();
  const std::string address = "127.0.0.1:" + port;
  char checksum[16];
  std::snprintf(checksum, sizeof(checksum), "%08x", vocabulary_->checksum());

  // Global options after the command (and in --flag=value form).
  auto [info_code, info] =
      RunCommand({ClientBinary(), "info", "--server", address, "--token", "reader-token"});
  EXPECT_EQ(info_code, 0) << info;
  EXPECT_NE(info.find(checksum), std::string::npos) << info;
  EXPECT_EQ(RunCommand({ClientBinary(), "--token=admin-token", "db", "create", "map",
                        "--server=" + address})
                .first,
            0);
  auto [list_code, list] = RunCommand({ClientBinary(), "db", "list", "--deadline-ms=5000",
                                       "--server", address, "--token", "reader-token"});
  EXPECT_EQ(list_code, 0) << list;
  EXPECT_NE(list.find("map  0 entries"), std::string::npos) << list;
  // Without a token: not authorised; with HBRB_TOKEN: accepted.
  unsetenv("HBRB_TOKEN");
  EXPECT_EQ(RunCommand({ClientBinary(), "--server", address, "info"}).first, 4);
  setenv("HBRB_TOKEN", "reader-token", 1);
  auto [env_code, env_info] = RunCommand({ClientBinary(), "info", "--server", address});
  unsetenv("HBRB_TOKEN");
  EXPECT_EQ(env_code, 0) << env_info;
  server.Signal(SIGTERM);
  EXPECT_EQ(server.Wait(), 0);

  // A misspelt key of the configuration file is refused like a misspelt flag.
  const std::string bad = (dir_.path() / "bad.toml").string();
  std::ofstream(bad) << "vocab = \"" << vocab_path_ << "\"\nlistne = \"127.0.0.1:0\"\n";
  auto [bad_code, bad_output] = RunCommand({ServerBinary(), "--config", bad});
  EXPECT_EQ(bad_code, 2) << bad_output;
  EXPECT_NE(bad_output.find("listne"), std::string::npos) << bad_output;
  auto [missing_code, missing] =
      RunCommand({ServerBinary(), "--config", (dir_.path() / "absent.toml").string()});
  EXPECT_EQ(missing_code, 2) << missing;
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

// Many databases written at once by concurrent writers while compactions
// run (a compaction every few kilobytes of log), the server killed at random
// moments, often inside a compaction: every acknowledged add of every
// database is back after each restart, exactly once, under its id.
TEST_F(ProcessTest, ManyDatabasesCompactingUnderWritersSurviveSigkill) {
  const std::string data_dir = (dir_.path() / "data").string();
  const auto num_words = static_cast<std::uint32_t>(vocabulary_->num_words());
  constexpr int kDatabases = 6;
  constexpr int kWriters = 4;
  constexpr int kRounds = 4;
  auto name = [](int d) { return "robot-" + std::to_string(d); };
  std::mutex mutex;  // Guards acknowledged.
  // (database, entry id) -> tag of each acknowledged add.
  std::map<std::pair<int, EntryId>, std::uint32_t> acknowledged;
  std::atomic<std::uint32_t> next_tag{0};
  std::mt19937 rng(11);
  const std::vector<std::string> compaction = {"--compact-mb", "0.01"};
  std::size_t compactions_seen = 0;
  for (int round = 0; round < kRounds; ++round) {
    ServerChild server(vocab_path_, data_dir, compaction);
    ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
    const std::string& startup = server.process().log();
    for (std::size_t at = startup.find("crash interrupted was completed"); at != std::string::npos;
         at = startup.find("crash interrupted was completed", at + 1)) {
      ++compactions_seen;
    }
    client::ClientOptions options;
    options.server = server.address();
    options.deadline = std::chrono::milliseconds(5000);
    client::Client client(options);
    if (round == 0) {
      for (int d = 0; d < kDatabases; ++d) client.CreateDatabase(name(d));
    } else {
      for (int d = 0; d < kDatabases; ++d) {
        const DatabaseInfo info = client.GetDatabase(name(d));
        std::size_t expected = 0;
        for (const auto& [key, tag] : acknowledged) expected += key.first == d ? 1 : 0;
        // Adds that reached the log just before a kill may be there too.
        EXPECT_GE(info.entries, expected) << name(d);
        EXPECT_LE(info.entries, expected + static_cast<std::size_t>(kWriters * round)) << name(d);
      }
      for (const auto& [key, tag] : acknowledged) {
        DatabaseQueryOptions query;
        query.max_results = 2;
        const std::vector<client::QueryHit> hits =
            client.Query(name(key.first), TaggedVector(tag, num_words), query, true);
        ASSERT_FALSE(hits.empty()) << name(key.first) << " entry " << key.second << " lost";
        EXPECT_EQ(hits[0].entry, key.second) << name(key.first) << " entry lost";
        EXPECT_EQ(hits[0].metadata, "tag-" + std::to_string(tag));
        if (hits.size() > 1) {
          EXPECT_LT(hits[1].score, hits[0].score) << "an entry twice";
        }
      }
    }
    std::atomic<bool> stop{false};
    std::vector<std::thread> writers;
    for (int w = 0; w < kWriters; ++w) {
      writers.emplace_back([&, w] {
        client::Client writer(options);
        for (int i = 0; !stop; ++i) {
          const int d = (w + i) % kDatabases;
          try {
            const std::uint32_t tag = next_tag++;
            const EntryId id =
                writer.AddEntry(name(d), TaggedVector(tag, num_words),
                                EntryMetadata{1.0 * tag, "tag-" + std::to_string(tag)});
            std::lock_guard lock(mutex);
            EXPECT_TRUE(acknowledged.emplace(std::make_pair(d, id), tag).second)
                << "id " << id << " given twice";
          } catch (const Error&) {
            return;  // The server went away mid-call: not acknowledged.
          }
        }
      });
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300 + rng() % 400));
    server.process().Signal(SIGKILL);
    EXPECT_EQ(server.process().Wait(), 128 + SIGKILL);
    stop = true;
    for (auto& writer : writers) writer.join();
  }
  ServerChild last(vocab_path_, data_dir, compaction);
  ASSERT_TRUE(last.started());
  EXPECT_EQ(last.Stop(), 0);
  EXPECT_GT(acknowledged.size(), 100u) << "too few writes got through to test anything";
  std::cout << acknowledged.size() << " adds acknowledged over " << kDatabases << " databases and "
            << kRounds << " kills; " << compactions_seen
            << " interrupted compactions completed at start-up\n";
}

// A database made of crafted files whose checksums are right (so only the
// decoder can catch them) is unavailable with DATA_LOSS naming its file; the
// other databases are served.
TEST_F(ProcessTest, CraftedChecksumValidFilesAreIsolatedToTheirDatabase) {
  const std::string data_dir = (dir_.path() / "data").string();
  {
    ServerChild server(vocab_path_, data_dir);
    ASSERT_TRUE(server.started());
    client::ClientOptions options;
    options.server = server.address();
    client::Client client(options);
    for (const char* name :
         {"good", "huge-word", "huge-count", "past-end", "log-huge-word", "log-huge-count"}) {
      client.CreateDatabase(name);
      client.AddEntry(name, BowVector{{3, 0.5}, {7, 0.5}}, EntryMetadata{1, "kept"});
    }
    EXPECT_EQ(server.Stop(), 0);  // Compacts: every snapshot holds its entry.
  }
  // Snapshot v4 layout: 8 magic, 4 version, 4 checksum, 4 scoring, 8 next id,
  // then 1 tag, 8 id, 8 time stamp, 4 + n metadata, 4 word count, words.
  const std::size_t metadata_at = 8 + 4 + 4 + 4 + 8 + 1 + 8 + 8;
  const std::size_t count_at = metadata_at + 4 + 4;  // "kept"
  auto rewrite = [&](const std::string& name, auto edit) {
    const std::string path = PlaceStore::SnapshotPath(data_dir, name);
    std::vector<std::uint8_t> bytes = ReadFileBytes(path);
    edit(bytes);
    const std::uint32_t crc = Crc32c(bytes.data(), bytes.size() - 4);
    std::memcpy(bytes.data() + bytes.size() - 4, &crc, 4);
    WriteFileAtomically(path, bytes.data(), bytes.size());
  };
  rewrite("huge-word", [&](std::vector<std::uint8_t>& b) {
    const std::uint32_t word = 0xFFFFFFF0u;
    std::memcpy(b.data() + count_at + 4, &word, 4);
  });
  rewrite("huge-count", [&](std::vector<std::uint8_t>& b) {
    const std::uint32_t count = 0xFFFFFFFFu;
    std::memcpy(b.data() + count_at, &count, 4);
  });
  rewrite("past-end", [&](std::vector<std::uint8_t>& b) {
    const std::uint32_t length = 1u << 30;  // Metadata running past the end.
    std::memcpy(b.data() + metadata_at, &length, 4);
  });
  // Checksummed log records adding an entry with a huge word id, and with a
  // word count far past the record's end.
  auto write_log_record = [&](const std::string& name, std::uint32_t words, WordId word) {
    ByteWriter payload;
    payload.U8(1);
    payload.U64(1);
    payload.F64(0);
    payload.SizedString("");
    payload.SizedString("");
    payload.U32(words);
    payload.U32(word);
    payload.F64(1.0);
    ByteWriter frame;
    const auto length = static_cast<std::uint32_t>(payload.size());
    frame.U32(length);
    frame.U32(Crc32c(payload.bytes().data(), payload.size(), Crc32c(&length, 4)));
    frame.Bytes(payload.bytes().data(), payload.size());
    const std::string path = PlaceStore::LogPath(data_dir, name);
    WriteFileAtomically(path, frame.bytes().data(), frame.size());
  };
  write_log_record("log-huge-word", 1, 0xFFFFFFF0u);
  write_log_record("log-huge-count", 0xFFFFFFF0u, 3);
  ServerChild server(vocab_path_, data_dir);
  ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
  client::ClientOptions options;
  options.server = server.address();
  client::Client client(options);
  EXPECT_EQ(client.GetDatabase("good").entries, 1u);
  EXPECT_EQ(client.Query("good", BowVector{{3, 0.5}, {7, 0.5}}).size(), 1u);
  std::vector<UnavailableDatabase> unavailable;
  client.ListDatabases(&unavailable);
  EXPECT_EQ(unavailable.size(), 5u);
  for (const char* name :
       {"huge-word", "huge-count", "past-end", "log-huge-word", "log-huge-count"}) {
    try {
      client.GetDatabase(name);
      ADD_FAILURE() << name << " was served";
    } catch (const client::RpcError& e) {
      EXPECT_EQ(e.status_code(), grpc::StatusCode::DATA_LOSS) << name;
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  // The files of the unavailable databases are left as they were.
  EXPECT_TRUE(std::filesystem::exists(PlaceStore::SnapshotPath(data_dir, "huge-word")));

  // A word id within the largest vocabulary but beyond the served one's words:
  // the first call serving that vocabulary makes the database unavailable,
  // naming the file, the offset and the id; the others stay served.
  EXPECT_EQ(server.Stop(), 0);
  const auto words = static_cast<std::uint32_t>(vocabulary_->num_words());
  {
    ServerChild writer(vocab_path_, data_dir);
    ASSERT_TRUE(writer.started());
    client::ClientOptions writer_options;
    writer_options.server = writer.address();
    client::Client(writer_options).CreateDatabase("log-beyond-vocabulary");
    EXPECT_EQ(writer.Stop(), 0);
  }
  write_log_record("log-beyond-vocabulary", 1, words);
  ServerChild restarted(vocab_path_, data_dir);
  ASSERT_TRUE(restarted.started()) << restarted.process().RestOfOutput();
  client::ClientOptions restarted_options;
  restarted_options.server = restarted.address();
  client::Client again(restarted_options);
  const std::string expected = PlaceStore::LogPath(data_dir, "log-beyond-vocabulary");
  for (int call = 0; call < 2; ++call) {
    try {
      again.Query("log-beyond-vocabulary", BowVector{{3, 1.0}});
      ADD_FAILURE() << "a database holding word id " << words << " of " << words
                    << " words was served";
    } catch (const client::RpcError& e) {
      EXPECT_EQ(e.status_code(), grpc::StatusCode::DATA_LOSS) << e.what();
      const std::string message = e.what();
      EXPECT_NE(message.find(expected + ": offset "), std::string::npos) << message;
      EXPECT_NE(message.find("word id " + std::to_string(words) + " beyond the " +
                             std::to_string(words) + " words"),
                std::string::npos)
          << message;
    }
  }
  EXPECT_EQ(again.Query("good", BowVector{{3, 0.5}, {7, 0.5}}).size(), 1u);
  EXPECT_TRUE(std::filesystem::exists(expected));
  EXPECT_EQ(restarted.Stop(), 0);
}

// Thousands of durable databases, all written to, under a descriptor limit
// far below their number: the server keeps a bounded set of log files open,
// and new clients can still connect.
TEST_F(ProcessTest, ThousandsOfDatabasesUnderALowDescriptorLimit) {
  const std::string data_dir = (dir_.path() / "data").string();
  constexpr int kDatabases = 2000;
  Process process({"/bin/sh", "-c", "ulimit -n 256 && exec \"$0\" \"$@\"", ServerBinary(),
                   "--vocab", vocab_path_, "--listen", "127.0.0.1:0", "--data-dir", data_dir,
                   "--log-level", "info", "--sync", "none", "--max-databases", "5000"});
  const std::string port = process.ReadUntil("(port ", ")");
  ASSERT_FALSE(port.empty()) << process.RestOfOutput();
  // The server logs a line per database: its output is drained, or it would
  // block on a full pipe.
  std::thread drain([&process] { process.RestOfOutput(); });
  client::ClientOptions options;
  options.server = "127.0.0.1:" + port;
  options.deadline = std::chrono::milliseconds(20000);
  std::vector<std::thread> writers;
  std::atomic<int> failures{0};
  for (int w = 0; w < 2; ++w) {
    writers.emplace_back([&, w] {
      client::Client writer(options);
      for (int d = w; d < kDatabases; d += 2) {
        try {
          const std::string name = "db" + std::to_string(d);
          writer.CreateDatabase(name);
          writer.AddEntry(name, BowVector{{static_cast<WordId>(d % 40), 1.0}});
        } catch (const Error& e) {
          if (failures++ < 3) ADD_FAILURE() << e.what();
        }
      }
    });
  }
  // New clients connect and are answered while the writers go on.
  for (int i = 0; i < 10; ++i) {
    client::Client fresh(options);
    EXPECT_NO_THROW(fresh.Info()) << "connection " << i;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  for (auto& writer : writers) writer.join();
  EXPECT_EQ(failures.load(), 0);
  client::Client last(options);
  std::vector<UnavailableDatabase> unavailable;
  EXPECT_EQ(last.ListDatabases(&unavailable).size(), static_cast<std::size_t>(kDatabases));
  EXPECT_EQ(last.GetDatabase("db1999").entries, 1u);
  process.Signal(SIGTERM);
  drain.join();
  EXPECT_EQ(process.Wait(), 0) << process.log();
  // Every one of them is back after a restart under the same limit.
  Process again({"/bin/sh", "-c", "ulimit -n 256 && exec \"$0\" \"$@\"", ServerBinary(), "--vocab",
                 vocab_path_, "--listen", "127.0.0.1:0", "--data-dir", data_dir, "--log-level",
                 "info"});
  const std::string again_port = again.ReadUntil("(port ", ")");
  ASSERT_FALSE(again_port.empty()) << again.RestOfOutput();
  options.server = "127.0.0.1:" + again_port;
  client::Client reopened(options);
  EXPECT_EQ(reopened.ListDatabases(&unavailable).size(), static_cast<std::size_t>(kDatabases));
  EXPECT_TRUE(unavailable.empty());
  EXPECT_EQ(reopened.GetDatabase("db7").entries, 1u);
  again.Signal(SIGTERM);
  EXPECT_EQ(again.Wait(), 0);
}

// ActivateVocabulary is recorded in the data directory: after a restart
// with the same --vocab the activated vocabulary is served again, and a
// database created after the swap is usable.
TEST_F(ProcessTest, ActivationSurvivesARestart) {
  const std::string data_dir = (dir_.path() / "data").string();
  std::uint32_t trained = 0;
  {
    ServerChild server(vocab_path_, data_dir);
    ASSERT_TRUE(server.started());
    client::ClientOptions options;
    options.server = server.address();
    client::Client client(options);
    client.CreateDatabase("before");
    std::vector<std::vector<std::uint8_t>> images;
    for (std::uint32_t i = 0; i < 6; ++i) images.push_back(testing::RandomDescriptors(200, i));
    TrainingJobOptions train;
    train.k = 4;
    train.L = 2;
    train.weighting = WeightingType::kTf;  // Every word is in every image: IDF would be 0.
    const std::string job = client.UploadTraining(train, images);
    ASSERT_EQ(client.WatchJob(job).state, JobState::kSucceeded);
    trained = client.ActivateVocabulary(job).checksum;
    ASSERT_NE(trained, vocabulary_->checksum());
    client.CreateDatabase("after");
    client.AddEntry("after", testing::RandomDescriptors(50, 99), EntryMetadata{5, "late"});
    EXPECT_EQ(server.Stop(), 0);
  }
  ServerChild restarted(vocab_path_, data_dir);
  ASSERT_TRUE(restarted.started()) << restarted.process().RestOfOutput();
  EXPECT_NE(restarted.process().log().find("serving the activated vocabulary"), std::string::npos)
      << restarted.process().log();
  client::ClientOptions options;
  options.server = restarted.address();
  client::Client client(options);
  EXPECT_EQ(client.Info().checksum, trained);
  const DatabaseInfo after = client.GetDatabase("after");
  EXPECT_TRUE(after.usable);
  EXPECT_EQ(after.entries, 1u);
  const std::vector<client::QueryHit> hits =
      client.Query("after", testing::RandomDescriptors(50, 99), {}, true);
  ASSERT_FALSE(hits.empty());
  EXPECT_EQ(hits[0].entry, 0u);
  EXPECT_EQ(hits[0].metadata, "late");
  // The database made before the swap belongs to the first vocabulary.
  EXPECT_FALSE(client.GetDatabase("before").usable);
  EXPECT_EQ(restarted.Stop(), 0);
}

}  // namespace
}  // namespace hbrb
