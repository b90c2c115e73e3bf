#include "hbrb/server/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <filesystem>

#include "hbrb/io/io.h"
#include "hbrb/server/services.h"
#include "hbrb/util/error.h"

namespace hbrb::server {
namespace {

std::string ReadText(const std::string& path, const char* what) {
  try {
    const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
    return std::string(bytes.begin(), bytes.end());
  } catch (const Error& e) {
    throw Error(e.code(), std::string(what) + ": " + e.what());
  }
}

std::shared_ptr<grpc::ServerCredentials> MakeCredentials(const ServerOptions& options) {
  if (options.tls_cert.empty() && options.tls_key.empty()) {
    if (!options.tls_client_ca.empty()) {
      throw Error(ErrorCode::kInvalidArgument, "--tls-client-ca needs --tls-cert and --tls-key");
    }
    return grpc::InsecureServerCredentials();
  }
  if (options.tls_cert.empty() || options.tls_key.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "TLS needs both --tls-cert and --tls-key");
  }
  grpc::SslServerCredentialsOptions ssl;
  ssl.pem_key_cert_pairs.push_back(
      {ReadText(options.tls_key, "--tls-key"), ReadText(options.tls_cert, "--tls-cert")});
  if (!options.tls_client_ca.empty()) {
    ssl.pem_root_certs = ReadText(options.tls_client_ca, "--tls-client-ca");
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(ssl);
}

}  // namespace

bool IsLoopbackAddress(const std::string& listen) {
  std::string host = listen;
  if (host.rfind("ipv4:", 0) == 0) host = host.substr(5);
  if (host.rfind("ipv6:", 0) == 0) host = host.substr(5);
  if (host.rfind("unix:", 0) == 0) return true;
  const std::size_t colon = host.rfind(':');
  if (colon != std::string::npos) host = host.substr(0, colon);
  return host == "localhost" || host.rfind("127.", 0) == 0 || host == "[::1]" || host == "::1";
}

Server::Server(ServedVocabularyPtr vocabulary, ServerOptions options, TrainerFunction trainer)
    : options_(std::move(options)),
      vocabulary_(std::move(vocabulary)),
      databases_(options_.data_dir, options_.durability),
      jobs_(std::make_unique<JobManager>(std::move(trainer), options_.jobs)),
      authorizer_(options_.tokens) {
  context_.vocabulary = &vocabulary_;
  context_.databases = &databases_;
  context_.jobs = jobs_.get();
  context_.authorizer = &authorizer_;
  context_.stats = &stats_;
  context_.max_upload_bytes = options_.max_upload_bytes;
}

Server::~Server() { Shutdown(std::chrono::milliseconds(0)); }

void Server::Start() {
  if (!options_.data_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(options_.data_dir, ec);
    if (ec || access(options_.data_dir.c_str(), W_OK) != 0) {
      throw Error(ErrorCode::kIo, "--data-dir " + options_.data_dir + ": not a writable directory" +
                                      (ec ? " (" + ec.message() + ")" : std::string()));
    }
    for (const DatabaseRecoveryOutcome& outcome : databases_.Recover()) {
      if (!outcome.recovered) {
        spdlog::error("database '{}' is unavailable (its files are left as they are): {}",
                      outcome.name, outcome.error);
        continue;
      }
      const DatabaseRecovery& r = outcome.recovery;
      spdlog::info(
          "database '{}' recovered: {} entries from {}, {} adds and {} erases replayed "
          "from its log ({} records already in the snapshot)",
          outcome.name, r.snapshot_entries, r.snapshot_path, r.replayed_adds, r.replayed_erases,
          r.skipped_records);
      if (r.log.dropped_bytes > 0) {
        spdlog::warn(
            "database '{}': dropped {} bytes at the end of its log ({}), copied to {}; a write "
            "torn by a crash was never acknowledged, but if the file was damaged otherwise the "
            "writes in those bytes are lost",
            outcome.name, r.log.dropped_bytes, r.log.reason, r.log.saved_tail_path);
      }
    }
  }
  const bool tls = !options_.tls_cert.empty();
  if (!IsLoopbackAddress(options_.listen) && (!tls || !authorizer_.enabled())) {
    spdlog::warn("listening on {} beyond loopback {}: anyone who can reach it can use it{}",
                 options_.listen,
                 !tls && !authorizer_.enabled() ? "without TLS or tokens"
                 : !tls                         ? "without TLS (tokens travel in clear)"
                                                : "without tokens",
                 "; pass --tls-cert/--tls-key and --tokens");
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options_.listen, MakeCredentials(options_), &port_);
  builder.SetMaxReceiveMessageSize(static_cast<int>(options_.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(options_.max_message_bytes));
  if (options_.threads > 0) {
    grpc::ResourceQuota quota("hbrb_server");
    quota.SetMaxThreads(options_.threads);
    builder.SetResourceQuota(quota);
  }
  vocabulary_service_ = MakeVocabularyService(context_);
  database_service_ = MakePlaceDatabaseService(context_);
  training_service_ = MakeTrainingService(context_);
  builder.RegisterService(vocabulary_service_.get());
  builder.RegisterService(database_service_.get());
  builder.RegisterService(training_service_.get());
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || port_ == 0) {
    server_.reset();
    throw Error(ErrorCode::kIo, "cannot listen on " + options_.listen +
                                    " (address in use, or not an address of this machine?)");
  }
  summary_thread_ = std::thread([this] { SummaryLoop(); });
}

void Server::SummaryLoop() {
  std::uint64_t last_requests = 0;
  std::uint64_t last_errors = 0;
  std::uint64_t last_micros = 0;
  std::unique_lock lock(mutex_);
  while (!stopping_summary_) {
    state_changed_.wait_for(lock, options_.summary_interval);
    if (stopping_summary_) break;
    const std::uint64_t requests = stats_.requests.load();
    const std::uint64_t errors = stats_.errors.load();
    const std::uint64_t micros = stats_.busy_micros.load();
    const std::uint64_t calls = requests - last_requests;
    if (calls > 0) {
      spdlog::info("last {} s: {} calls, {} errors, {:.1f} us mean handler time",
                   options_.summary_interval.count(), calls, errors - last_errors,
                   static_cast<double>(micros - last_micros) / static_cast<double>(calls));
    }
    last_requests = requests;
    last_errors = errors;
    last_micros = micros;
  }
}

void Server::Shutdown(std::chrono::milliseconds grace) {
  {
    std::lock_guard lock(mutex_);
    if (shut_down_) return;
    stopping_summary_ = true;
  }
  state_changed_.notify_all();
  if (summary_thread_.joinable()) summary_thread_.join();
  if (server_ != nullptr) {
    if (auto* health = server_->GetHealthCheckService()) health->Shutdown();
    server_->Shutdown(std::chrono::system_clock::now() + grace);
    server_->Wait();
  }
  if (server_ != nullptr && !options_.data_dir.empty()) {
    const std::vector<std::string> errors = databases_.CompactAll();
    for (const std::string& error : errors) {
      spdlog::error("compaction at shutdown failed (the log keeps every write): {}", error);
    }
    spdlog::info("compacted {} databases in {}", databases_.List().size() - errors.size(),
                 options_.data_dir);
    databases_.Release();
  }
  {
    std::lock_guard lock(mutex_);
    shut_down_ = true;
  }
  state_changed_.notify_all();
}

void Server::Wait() {
  std::unique_lock lock(mutex_);
  state_changed_.wait(lock, [this] { return shut_down_; });
}

}  // namespace hbrb::server
