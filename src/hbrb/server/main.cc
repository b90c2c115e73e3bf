// hbrb_server: serves a vocabulary, place databases and training over gRPC.
#include <signal.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <system_error>
#include <type_traits>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/server/active_vocabulary.h"
#include "hbrb/server/log_queue.h"
#include "hbrb/server/server.h"
#include "hbrb/server/trainer.h"
#include "hbrb/util/cli.h"
#include "hbrb/util/error.h"

namespace {

using namespace hbrb::cli;  // NOLINT: the command-line plumbing of every program.

// The command line: ServerOptions and what main() needs besides.
struct Args {
  hbrb::server::ServerOptions options;
  std::string vocab;
  std::string tokens;
  std::string log_level = "info";
  std::string sync = "group-commit";
  double compact_mb = 64;
  std::size_t max_message_mb = 64;
  std::size_t max_transport_memory_mb = 1024;
  std::size_t max_upload_mb = 1024;
  std::size_t train_memory_mb = 2048;
  int train_threads = 1;
  long long summary_seconds = 60;
  std::string access_log = "on";
  bool no_training = false;
};

void AddOptions(CLI::App& app, Args& args) {
  hbrb::server::ServerOptions& options = args.options;
  app.formatter(std::make_shared<UsageFormatter>("usage: hbrb_server --vocab FILE [options]"));
  app.description(
      "Serves a bag-of-words vocabulary over gRPC (package hbrb.v1): transforms, scores,\n"
      "place databases and vocabulary training, with the grpc.health.v1 health service\n"
      "and server reflection.");
  app.set_version_flag("--version", std::string("hbrb_server ") + HBRB_VERSION);
  app.set_config("--config", "",
                 "read options from FILE (INI or TOML: `listen = \"host:port\"`,\n"
                 "one long option name per line; the command line wins)");
  app.allow_config_extras(CLI::config_extras_mode::error);  // A misspelt key is an error.
  app.add_option("--vocab", args.vocab, "vocabulary to serve, any format hbrb reads (required)");
  app.add_option("--listen", options.listen, "address to listen on (HOST:PORT)")
      ->capture_default_str();
  app.add_option("--data-dir", options.data_dir,
                 "keep place databases here, durably: every acknowledged add or erase\n"
                 "survives a restart or a crash");
  app.add_option("--sync", args.sync,
                 "when an acknowledged write is on disk: every-write (one fdatasync per\n"
                 "write), group-commit (concurrent writes share one), none (left to the\n"
                 "OS: tests only)")
      ->check(CLI::IsMember({"every-write", "group-commit", "none"}))
      ->capture_default_str();
  AddReal(app, "--compact-mb", args.compact_mb,
          "compact a database's log into a new snapshot once it is longer than X MiB\n"
          "and than the snapshot",
          CLI::PositiveNumber);
  AddNumber(app, "--max-databases", options.max_databases,
            "place databases at most (CreateDatabase beyond: RESOURCE_EXHAUSTED)", std::size_t{1},
            std::size_t{1} << 20);
  AddNumber(app, "--max-entries", options.store.max_entries,
            "entries per place database at most (adds beyond: RESOURCE_EXHAUSTED)", std::size_t{1},
            std::size_t{hbrb::kMaxEntryId});
  AddNumber(app, "--max-metadata-bytes", options.store.max_metadata_bytes,
            "metadata bytes of one database entry at most", std::size_t{0}, std::size_t{32} << 20);
  AddNumber(app, "--max-open-logs", options.logs.max_open_files,
            "database log files kept open at once, idle ones closed beyond (default:\n"
            "a quarter of the descriptor limit, 16..1024)",
            std::size_t{1}, std::size_t{1} << 20);
  AddNumber(app, "--sync-threads", options.logs.sync_threads,
            "threads running the group commits of every database", 1, 64);
  AddNumber(app, "--threads", options.threads, "cap on gRPC threads (default: gRPC's choice)", 1,
            4096);
  AddNumber(app, "--max-message-mb", args.max_message_mb,
            "largest request or response message, MiB", std::size_t{1}, std::size_t{2047});
  AddNumber(app, "--max-transport-memory-mb", args.max_transport_memory_mb,
            "memory gRPC may hold for the calls of every client at once, MiB (beyond:\n"
            "new calls RESOURCE_EXHAUSTED); at least twice --max-message-mb",
            std::size_t{2}, std::size_t{1} << 24);
  AddNumber(app, "--max-upload-mb", args.max_upload_mb, "largest training upload, MiB",
            std::size_t{1}, std::size_t{1} << 24);
  AddNumber(app, "--train-memory-mb", args.train_memory_mb,
            "training data held at once, all jobs, MiB", std::size_t{1}, std::size_t{1} << 24);
  AddNumber(app, "--train-queue", options.jobs.max_queued_jobs, "training jobs allowed to wait",
            std::size_t{1}, std::size_t{1} << 20);
  AddNumber(app, "--train-threads", args.train_threads,
            "threads of a training job unless it asks for a number", 1, 4096);
  AddNumber(app, "--max-train-threads", options.max_train_threads,
            "most threads a training job may ask for, 0 = the hardware threads", 0, 4096);
  AddNumber(app, "--kept-jobs", options.jobs.max_kept_jobs,
            "finished training jobs remembered (oldest go)", std::size_t{1}, std::size_t{1} << 20);
  AddNumber(app, "--kept-results", options.jobs.max_kept_results,
            "succeeded jobs whose vocabulary can still be downloaded or activated", std::size_t{1},
            std::size_t{1} << 20);
  app.add_flag("--no-training", args.no_training,
               "refuse training uploads (UNIMPLEMENTED): a replica that only serves");
  AddNumber(app, "--summary-seconds", args.summary_seconds,
            "period of the info-level request summary", 1LL, 1LL << 31);
  app.add_option("--access-log", args.access_log,
                 "on: log one info-level line per finished call (method, peer, status,\n"
                 "latency, bytes); off: none")
      ->check(CLI::IsMember({"on", "off"}))
      ->capture_default_str();
  app.add_option("--metrics-listen", options.metrics_listen,
                 "serve Prometheus metrics (GET /metrics) on HOST:PORT, e.g.\n"
                 "127.0.0.1:9464; port 0 picks a free one; default: no endpoint");
  app.add_option("--log-level", args.log_level, "trace, debug, info, warn, error, critical or off")
      ->check(CLI::IsMember(
          {"trace", "debug", "info", "warn", "warning", "error", "err", "critical", "off"}))
      ->capture_default_str();
  CLI::Option* tls_cert =
      app.add_option("--tls-cert", options.tls_cert, "PEM certificate: serve over TLS");
  CLI::Option* tls_key =
      app.add_option("--tls-key", options.tls_key, "PEM private key of --tls-cert")
          ->envname("HBRB_TLS_KEY_FILE");
  tls_cert->needs(tls_key);
  tls_key->needs(tls_cert);
  app.add_option("--tls-client-ca", options.tls_client_ca,
                 "PEM CA: require client certificates signed by it (mTLS)")
      ->needs(tls_cert);
  app.add_option("--tokens", args.tokens,
                 "bearer tokens, one '<token> <role>[,<role>...]' per line; roles: read,\n"
                 "write, train, admin")
      ->envname("HBRB_TOKENS_FILE");
  app.footer(
      "Exit codes: 0 after a clean shutdown (SIGINT/SIGTERM), 1 on a start-up error,\n"
      "2 on a usage error.");
}

// The exit status, once the log's queued lines are written. When stdout is
// not being read they cannot be: the process then ends without waiting for
// the log's writer (everything else is stopped and on disk by now), and
// without a word, since stderr may be the same unread pipe.
int Exit(int code) {
  if (!hbrb::server::DrainLogQueue(std::chrono::seconds(2))) std::_Exit(code);
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  CLI::App app(std::string(), "hbrb_server");
  AddOptions(app, args);
  if (const int code = ParseCli(app, argc, argv); code >= 0) return code;
  if (args.vocab.empty()) return CliUsageError(app, "--vocab FILE is required");
  if (args.max_transport_memory_mb / 2 < args.max_message_mb) {
    return CliUsageError(
        app, "--max-transport-memory-mb " + std::to_string(args.max_transport_memory_mb) +
                 " must be at least twice --max-message-mb " + std::to_string(args.max_message_mb));
  }
  hbrb::server::ServerOptions& options = args.options;
  options.store.sync = args.sync == "every-write" ? hbrb::SyncPolicy::kEveryWrite
                       : args.sync == "none"      ? hbrb::SyncPolicy::kNone
                                                  : hbrb::SyncPolicy::kGroupCommit;
  options.store.compact_log_bytes = static_cast<std::uint64_t>(args.compact_mb * (1 << 20));
  options.max_message_bytes = args.max_message_mb << 20;
  options.max_transport_memory_bytes = args.max_transport_memory_mb << 20;
  options.max_upload_bytes = args.max_upload_mb << 20;
  options.jobs.memory_limit_bytes = args.train_memory_mb << 20;
  options.summary_interval = std::chrono::seconds(args.summary_seconds);
  options.access_log = args.access_log == "on";
  spdlog::set_level(spdlog::level::from_str(args.log_level));

  // Signals are taken synchronously by the main thread; every other thread
  // inherits the blocked mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  hbrb::server::UseLogQueue();

  try {
    // Every option and input file is checked before the vocabulary, which can
    // take long to load.
    options.Check();
    for (const std::string* file :
         {&args.vocab, &args.tokens, &options.tls_cert, &options.tls_key, &options.tls_client_ca}) {
      if (file->empty()) continue;
      std::error_code error;
      if (!std::filesystem::is_regular_file(*file, error) || ::access(file->c_str(), R_OK) != 0) {
        throw hbrb::Error(hbrb::ErrorCode::kNotFound, *file + ": no such readable file");
      }
    }
    if (!args.tokens.empty()) options.tokens = hbrb::server::TokenTable::Load(args.tokens);
    // A vocabulary activated earlier (recorded in the data directory) is
    // served again; --vocab is the first one and the fallback.
    std::string vocab_path = args.vocab;
    std::optional<hbrb::LoadedVocabulary> activated;
    try {
      if (const auto active = hbrb::server::ActiveVocabularyFile(options.data_dir)) {
        spdlog::info("loading the vocabulary activated earlier: {}", *active);
        activated = hbrb::LoadVocabulary(*active);
        vocab_path = *active;
        spdlog::info("serving the activated vocabulary {} in place of --vocab {}", *active,
                     args.vocab);
      }
    } catch (const hbrb::Error& e) {
      spdlog::error("the activated vocabulary cannot be served ({}); falling back to --vocab {}",
                    e.what(), args.vocab);
    }
    if (!activated) spdlog::info("loading vocabulary {}", vocab_path);
    hbrb::LoadedVocabulary loaded =
        activated ? std::move(*activated) : hbrb::LoadVocabulary(vocab_path);
    const auto& vocabulary = *loaded.vocabulary;
    spdlog::info("vocabulary: k={} L={} {} words, {} / {}, checksum {:08x}, {} format",
                 vocabulary.k(), vocabulary.L(), vocabulary.num_words(),
                 hbrb::ScoringName(vocabulary.scoring()),
                 hbrb::WeightingName(vocabulary.weighting()), vocabulary.checksum(),
                 hbrb::FormatName(loaded.format));
    hbrb::server::Server server(
        hbrb::server::MakeServedVocabulary(loaded.vocabulary, loaded.format, vocab_path), options,
        args.no_training ? hbrb::server::TrainerFunction()
                         : hbrb::server::LibraryTrainer(args.train_threads));
    server.Start();
    spdlog::info("hbrb_server {} listening on {} (port {}){}{}", HBRB_VERSION, options.listen,
                 server.port(), options.tls_cert.empty() ? "" : ", TLS",
                 options.tokens ? ", tokens required" : "");
    int received = 0;
    sigwait(&signals, &received);
    spdlog::info("{} received: shutting down", received == SIGINT ? "SIGINT" : "SIGTERM");
    server.Shutdown();
    spdlog::info("stopped");
    return Exit(0);
  } catch (const hbrb::Error& e) {
    std::fprintf(stderr, "hbrb_server: %s\n", e.what());
    return Exit(1);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hbrb_server: unexpected error: %s\n", e.what());
    return Exit(1);
  }
}
