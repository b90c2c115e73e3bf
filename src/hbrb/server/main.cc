// hbrb_server: serves a vocabulary, place databases and training over gRPC.
#include <signal.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

#include "hbrb/io/io.h"
#include "hbrb/server/server.h"
#include "hbrb/server/trainer.h"
#include "hbrb/util/error.h"

namespace {

constexpr const char* kUsage = R"(Usage: hbrb_server --vocab FILE [options]

Serves a bag-of-words vocabulary over gRPC (package hbrb.v1): transforms, scores,
place databases and vocabulary training, with the grpc.health.v1 health service
and server reflection.

  --vocab FILE            vocabulary to serve, any format hbrb reads (required)
  --listen HOST:PORT      address to listen on (default 127.0.0.1:50051)
  --data-dir DIR          keep place databases here, durably: every acknowledged
                          add or erase survives a restart or a crash
  --sync POLICY           when an acknowledged write is on disk: every-write (one
                          fdatasync per write), group-commit (concurrent writes
                          share one; default), none (left to the OS: tests only)
  --compact-mb X          compact a database's log into a new snapshot once it
                          is longer than X MiB and than the snapshot (default 64)
  --threads N             cap on gRPC threads (default: gRPC's choice)
  --max-message-mb N      largest request or response message (default 64)
  --max-upload-mb N       largest training upload (default 1024)
  --train-memory-mb N     training data held at once, all jobs (default 2048)
  --train-queue N         training jobs allowed to wait (default 4)
  --train-threads N       threads of a training job (default 1)
  --log-level LEVEL       trace, debug, info, warn, error (default info);
                          debug logs one line per call
  --tls-cert FILE         PEM certificate: serve over TLS
  --tls-key FILE          PEM private key of --tls-cert
  --tls-client-ca FILE    PEM CA: require client certificates signed by it (mTLS)
  --tokens FILE           bearer tokens, one '<token> <role>[,<role>...]' per line;
                          roles: read, write, train, admin
  --help                  show this help
  --version               print the version

Exit codes: 0 after a clean shutdown (SIGINT/SIGTERM), 1 on a start-up error,
2 on a usage error.
)";

[[noreturn]] void UsageError(const std::string& message) {
  std::fprintf(stderr, "hbrb_server: %s\nRun 'hbrb_server --help' for usage.\n", message.c_str());
  std::exit(2);
}

std::size_t ParsePositive(const std::string& flag, const std::string& value) {
  try {
    std::size_t used = 0;
    const long long parsed = std::stoll(value, &used);
    if (used == value.size() && parsed > 0) return static_cast<std::size_t>(parsed);
  } catch (const std::exception&) {
  }
  UsageError(flag + " expects a positive integer, got '" + value + "'");
}

double ParsePositiveReal(const std::string& flag, const std::string& value) {
  try {
    std::size_t used = 0;
    const double parsed = std::stod(value, &used);
    if (used == value.size() && parsed > 0 && std::isfinite(parsed)) return parsed;
  } catch (const std::exception&) {
  }
  UsageError(flag + " expects a positive number, got '" + value + "'");
}

}  // namespace

int main(int argc, char** argv) {
  using hbrb::server::ServerOptions;
  ServerOptions options;
  std::string vocab_path;
  std::string tokens_path;
  std::string log_level = "info";
  int train_threads = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "--help" || flag == "-h") {
      std::cout << kUsage;
      return 0;
    }
    if (flag == "--version") {
      std::cout << "hbrb_server " << HBRB_VERSION << "\n";
      return 0;
    }
    if (i + 1 >= argc) UsageError("unknown flag or missing value: " + flag);
    const std::string value = argv[++i];
    if (flag == "--vocab")
      vocab_path = value;
    else if (flag == "--listen")
      options.listen = value;
    else if (flag == "--data-dir")
      options.data_dir = value;
    else if (flag == "--sync") {
      if (value == "every-write")
        options.durability.sync = hbrb::SyncPolicy::kEveryWrite;
      else if (value == "group-commit")
        options.durability.sync = hbrb::SyncPolicy::kGroupCommit;
      else if (value == "none")
        options.durability.sync = hbrb::SyncPolicy::kNone;
      else
        UsageError("--sync expects every-write, group-commit or none, got '" + value + "'");
    } else if (flag == "--compact-mb")
      options.durability.compact_log_bytes =
          static_cast<std::uint64_t>(ParsePositiveReal(flag, value) * (1 << 20));
    else if (flag == "--threads")
      options.threads = static_cast<int>(ParsePositive(flag, value));
    else if (flag == "--max-message-mb")
      options.max_message_bytes = ParsePositive(flag, value) << 20;
    else if (flag == "--max-upload-mb")
      options.max_upload_bytes = ParsePositive(flag, value) << 20;
    else if (flag == "--train-memory-mb")
      options.jobs.memory_limit_bytes = ParsePositive(flag, value) << 20;
    else if (flag == "--train-queue")
      options.jobs.max_queued_jobs = ParsePositive(flag, value);
    else if (flag == "--train-threads")
      train_threads = static_cast<int>(ParsePositive(flag, value));
    else if (flag == "--log-level")
      log_level = value;
    else if (flag == "--tls-cert")
      options.tls_cert = value;
    else if (flag == "--tls-key")
      options.tls_key = value;
    else if (flag == "--tls-client-ca")
      options.tls_client_ca = value;
    else if (flag == "--tokens")
      tokens_path = value;
    else
      UsageError("unknown flag " + flag);
  }
  if (vocab_path.empty()) UsageError("--vocab FILE is required");
  const spdlog::level::level_enum level = spdlog::level::from_str(log_level);
  if (level == spdlog::level::off && log_level != "off") {
    UsageError("--log-level must be trace, debug, info, warn, error or off");
  }
  spdlog::set_level(level);

  // Signals are taken synchronously by the main thread; every other thread
  // inherits the blocked mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  try {
    if (!tokens_path.empty()) options.tokens = hbrb::server::TokenTable::Load(tokens_path);
    spdlog::info("loading vocabulary {}", vocab_path);
    hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(vocab_path);
    const auto& vocabulary = *loaded.vocabulary;
    spdlog::info("vocabulary: k={} L={} {} words, {} / {}, checksum {:08x}, {} format",
                 vocabulary.k(), vocabulary.L(), vocabulary.num_words(),
                 hbrb::ScoringName(vocabulary.scoring()),
                 hbrb::WeightingName(vocabulary.weighting()), vocabulary.checksum(),
                 hbrb::FormatName(loaded.format));
    hbrb::server::Server server(
        hbrb::server::MakeServedVocabulary(loaded.vocabulary, loaded.format, vocab_path), options,
        hbrb::server::LibraryTrainer(train_threads));
    server.Start();
    spdlog::info("hbrb_server {} listening on {} (port {}){}{}", HBRB_VERSION, options.listen,
                 server.port(), options.tls_cert.empty() ? "" : ", TLS",
                 options.tokens ? ", tokens required" : "");
    int received = 0;
    sigwait(&signals, &received);
    spdlog::info("{} received: shutting down", received == SIGINT ? "SIGINT" : "SIGTERM");
    server.Shutdown();
    spdlog::info("stopped");
    return 0;
  } catch (const hbrb::Error& e) {
    std::fprintf(stderr, "hbrb_server: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hbrb_server: unexpected error: %s\n", e.what());
    return 1;
  }
}
