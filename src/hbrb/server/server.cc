#include "hbrb/server/server.h"

#include <arpa/inet.h>
#include <grpc/grpc.h>
#include <grpc/grpc_security.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/auth_metadata_processor.h>
#include <netdb.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <map>
#include <string_view>
#include <thread>

#ifdef HBRB_HAVE_OPENSSL
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#endif

#include "grpc/health/v1/health.pb.h"
#include "hbrb/io/io.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/access_log.h"
#include "hbrb/server/log_queue.h"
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

// Warns when a secret file (token table, TLS key) can be read by group or
// others.
void WarnIfReadableByOthers(const std::string& path, const char* what) {
  struct stat info {};
  if (path.empty() || ::stat(path.c_str(), &info) != 0) return;
  if ((info.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    spdlog::warn("{} {} is accessible by group or others (mode {:04o}); chmod 600 it", what, path,
                 static_cast<unsigned>(info.st_mode & 07777));
  }
}

enum class PemKind { kCertificates, kPrivateKey };

// Reads a PEM file and checks that it holds what it should: one or more
// certificates, or a private key. Throws Error naming the flag and the file.
std::string ReadPem(const std::string& path, const char* what, PemKind kind) {
  const std::string text = ReadText(path, what);
  const std::string where = std::string(what) + " " + path;
  if (text.empty()) throw Error(ErrorCode::kInvalidArgument, where + ": the file is empty");
  const char* marker = "-----BEGIN ";
  if (text.find(marker) == std::string::npos) {
    throw Error(ErrorCode::kInvalidArgument, where + ": not a PEM file (no '-----BEGIN' line)");
  }
#ifdef HBRB_HAVE_OPENSSL
  BIO* bio = BIO_new_mem_buf(text.data(), static_cast<int>(text.size()));
  if (bio == nullptr) throw Error(ErrorCode::kInternal, where + ": out of memory");
  bool ok = false;
  if (kind == PemKind::kCertificates) {
    X509* certificate = PEM_read_bio_X509(bio, nullptr, nullptr, nullptr);
    ok = certificate != nullptr;
    X509_free(certificate);
  } else {
    EVP_PKEY* key = PEM_read_bio_PrivateKey(bio, nullptr, nullptr, nullptr);
    ok = key != nullptr;
    EVP_PKEY_free(key);
  }
  BIO_free(bio);
  std::string reason;
  if (!ok) {
    char buffer[256] = {};
    ERR_error_string_n(ERR_get_error(), buffer, sizeof(buffer));
    reason = buffer;
  }
  ERR_clear_error();
  if (!ok) {
    throw Error(ErrorCode::kInvalidArgument,
                where +
                    (kind == PemKind::kCertificates ? ": no readable PEM certificate ("
                                                    : ": no readable PEM private key (") +
                    reason + ")");
  }
#else
  const char* expected =
      kind == PemKind::kCertificates ? "-----BEGIN CERTIFICATE-----" : "PRIVATE KEY-----";
  if (text.find(expected) == std::string::npos) {
    throw Error(
        ErrorCode::kInvalidArgument,
        where + (kind == PemKind::kCertificates ? ": no PEM certificate" : ": no PEM private key"));
  }
#endif
  return text;
}

// The key must be the certificate's (else gRPC fails only when binding).
void CheckKeyMatches(const std::string& cert, const std::string& key,
                     const ServerOptions& options) {
#ifdef HBRB_HAVE_OPENSSL
  BIO* cert_bio = BIO_new_mem_buf(cert.data(), static_cast<int>(cert.size()));
  BIO* key_bio = BIO_new_mem_buf(key.data(), static_cast<int>(key.size()));
  X509* certificate = cert_bio ? PEM_read_bio_X509(cert_bio, nullptr, nullptr, nullptr) : nullptr;
  EVP_PKEY* private_key =
      key_bio ? PEM_read_bio_PrivateKey(key_bio, nullptr, nullptr, nullptr) : nullptr;
  const bool match = certificate != nullptr && private_key != nullptr &&
                     X509_check_private_key(certificate, private_key) == 1;
  X509_free(certificate);
  EVP_PKEY_free(private_key);
  BIO_free(cert_bio);
  BIO_free(key_bio);
  ERR_clear_error();
  if (!match) {
    throw Error(
        ErrorCode::kInvalidArgument,
        "--tls-key " + options.tls_key + ": not the private key of --tls-cert " + options.tls_cert);
  }
#else
  (void)cert;
  (void)key;
  (void)options;
#endif
}

// Is some process already listening on host:port (TCP)? Used to name the
// reason when gRPC cannot bind.
bool AddressInUse(const std::string& listen) {
  std::string address = listen;
  if (address.rfind("ipv4:", 0) == 0 || address.rfind("ipv6:", 0) == 0) address = address.substr(5);
  if (address.rfind("unix:", 0) == 0) return false;
  const std::size_t colon = address.rfind(':');
  if (colon == std::string::npos) return false;
  std::string host = address.substr(0, colon);
  const std::string port = address.substr(colon + 1);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  if (port.empty() || port == "0") return false;
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE;
  addrinfo* found = nullptr;
  if (getaddrinfo(host.empty() || host == "*" ? nullptr : host.c_str(), port.c_str(), &hints,
                  &found) != 0) {
    return false;
  }
  bool in_use = false;
  for (addrinfo* a = found; a != nullptr && !in_use; a = a->ai_next) {
    const int fd = ::socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd < 0) continue;
    if (::bind(fd, a->ai_addr, a->ai_addrlen) != 0 && errno == EADDRINUSE) in_use = true;
    ::close(fd);
  }
  freeaddrinfo(found);
  return in_use;
}

// With a token table, rejects calls without a known bearer token while their
// metadata arrives, before the request body is read or parsed. Roles are
// checked by the handlers (Authorizer::Check). The health service stays open
// to probes without a token. A refused call never reaches a handler or the
// access log's interceptor: it is counted and logged here.
grpc::Status CheckCallMetadata(const MetadataCheck& check,
                               const std::multimap<grpc::string_ref, grpc::string_ref>& metadata) {
  std::string_view method;
  auto path = metadata.find(":path");
  if (path != metadata.end()) {
    method = std::string_view(path->second.data(), path->second.size());
    if (method.rfind("/grpc.health.v1.Health/", 0) == 0) return grpc::Status::OK;
  }
  auto it = metadata.find("authorization");
  grpc::Status status =
      check.authorizer->Authenticate(it == metadata.end() ? nullptr : &it->second);
  if (!status.ok()) {
    // hbrb.v1's methods by their names (a bounded set); anything else as one.
    std::string name = "(other)";
    if (method.rfind("/hbrb.v1.", 0) == 0 && method.size() <= 128) {
      name = std::string(method.substr(method.rfind('/') + 1));
    }
    check.stats->requests.fetch_add(1, std::memory_order_relaxed);
    check.stats->errors.fetch_add(1, std::memory_order_relaxed);
    check.stats->calls.Record(name, status.error_code(), 0);
    if (check.access_log) {
      spdlog::info("call {}: {} at the metadata stage: {}",
                   proto::Abbreviate(method.empty() ? "(no path)" : method.substr(1), 128),
                   StatusCodeName(status.error_code()), status.error_message());
    }
  }
  return status;
}

class TokenMetadataProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenMetadataProcessor(const MetadataCheck* check) : check_(check) {}
  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext*, OutputMetadata*,
                       OutputMetadata*) override {
    return CheckCallMetadata(*check_, auth_metadata);
  }

 private:
  const MetadataCheck* check_;
};

// Insecure credentials that reject calls without a known token while their
// metadata arrives. gRPC 1.51's InsecureServerCredentials() aborts on
// SetAuthMetadataProcessor, but its core credentials (which run the server
// auth filter) take a processor: this wraps them with one.
class InsecureTokenCredentials final : public grpc::ServerCredentials {
 public:
  explicit InsecureTokenCredentials(const MetadataCheck* check)
      : credentials_(grpc_insecure_server_credentials_create()) {
    grpc_auth_metadata_processor processor{};
    processor.process = &InsecureTokenCredentials::Process;
    processor.destroy = nullptr;
    // The core credentials outlive this object (the server holds them): the
    // state is the Server's MetadataCheck, which lives as long as the Server.
    processor.state = const_cast<MetadataCheck*>(check);
    grpc_server_credentials_set_auth_metadata_processor(credentials_, processor);
  }
  ~InsecureTokenCredentials() override { grpc_server_credentials_release(credentials_); }
  void SetAuthMetadataProcessor(const std::shared_ptr<grpc::AuthMetadataProcessor>&) override {}

 private:
  int AddPortToServer(const std::string& addr, grpc_server* server) override {
    return grpc_server_add_http2_port(server, addr.c_str(), credentials_);
  }

  static void Process(void* state, grpc_auth_context*, const grpc_metadata* md, std::size_t count,
                      grpc_process_auth_metadata_done_cb done, void* user_data) {
    const auto* check = static_cast<const MetadataCheck*>(state);
    std::multimap<grpc::string_ref, grpc::string_ref> metadata;
    for (std::size_t i = 0; i < count; ++i) {
      metadata.emplace(
          grpc::string_ref(reinterpret_cast<const char*>(GRPC_SLICE_START_PTR(md[i].key)),
                           GRPC_SLICE_LENGTH(md[i].key)),
          grpc::string_ref(reinterpret_cast<const char*>(GRPC_SLICE_START_PTR(md[i].value)),
                           GRPC_SLICE_LENGTH(md[i].value)));
    }
    const grpc::Status status = CheckCallMetadata(*check, metadata);
    done(user_data, nullptr, 0, nullptr, 0, static_cast<grpc_status_code>(status.error_code()),
         status.ok() ? nullptr : status.error_message().c_str());
  }

  grpc_server_credentials* credentials_;
};

std::shared_ptr<grpc::ServerCredentials> MakeCredentials(const ServerOptions& options,
                                                         const MetadataCheck& check) {
  const Authorizer& authorizer = *check.authorizer;
  if (options.tls_cert.empty() && options.tls_key.empty()) {
    if (!options.tls_client_ca.empty()) {
      throw Error(ErrorCode::kInvalidArgument, "--tls-client-ca needs --tls-cert and --tls-key");
    }
    if (authorizer.enabled()) return std::make_shared<InsecureTokenCredentials>(&check);
    return grpc::InsecureServerCredentials();
  }
  if (options.tls_cert.empty() || options.tls_key.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "TLS needs both --tls-cert and --tls-key");
  }
  grpc::SslServerCredentialsOptions ssl;
  WarnIfReadableByOthers(options.tls_key, "TLS key --tls-key");
  std::string cert = ReadPem(options.tls_cert, "--tls-cert", PemKind::kCertificates);
  std::string key = ReadPem(options.tls_key, "--tls-key", PemKind::kPrivateKey);
  CheckKeyMatches(cert, key, options);
  ssl.pem_key_cert_pairs.push_back({std::move(key), std::move(cert)});
  if (!options.tls_client_ca.empty()) {
    ssl.pem_root_certs = ReadPem(options.tls_client_ca, "--tls-client-ca", PemKind::kCertificates);
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::SslServerCredentials(ssl);
  if (authorizer.enabled()) {
    credentials->SetAuthMetadataProcessor(std::make_shared<TokenMetadataProcessor>(&check));
  }
  return credentials;
}

DatabaseRegistryOptions RegistryOptions(const ServerOptions& options) {
  DatabaseRegistryOptions registry;
  registry.data_dir = options.data_dir;
  registry.store = options.store;
  registry.logs = options.logs;
  registry.max_databases = options.max_databases;
  return registry;
}

}  // namespace

void ServerOptions::Check() const {
  if (summary_interval.count() <= 0) {
    throw Error(ErrorCode::kInvalidArgument, "summary_interval must be positive");
  }
  if (!metrics_listen.empty()) SplitHostPort(metrics_listen, "--metrics-listen");
  if (max_transport_memory_bytes / 2 < max_message_bytes) {
    throw Error(ErrorCode::kInvalidArgument,
                "max_transport_memory_bytes (--max-transport-memory-mb " +
                    std::to_string(max_transport_memory_bytes >> 20) +
                    ") must be at least twice max_message_bytes (--max-message-mb " +
                    std::to_string(max_message_bytes >> 20) + ")");
  }
}

void ServerStats::Record(const char* method, const grpc::ServerContextBase& /*context*/,
                         const grpc::Status& status, std::chrono::steady_clock::duration elapsed) {
  const auto nanos = static_cast<std::uint64_t>(std::max<std::int64_t>(
      0, std::chrono::duration_cast<std::chrono::nanoseconds>(elapsed).count()));
  requests.fetch_add(1, std::memory_order_relaxed);
  busy_micros.fetch_add(nanos / 1000, std::memory_order_relaxed);
  if (!status.ok()) errors.fetch_add(1, std::memory_order_relaxed);
  calls.Record(method, status.error_code(), nanos);
}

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
      databases_(RegistryOptions(options_)),
      jobs_(std::make_unique<JobManager>(std::move(trainer), options_.jobs)),
      authorizer_(options_.tokens) {
  context_.vocabulary = &vocabulary_;
  context_.databases = &databases_;
  context_.jobs = jobs_.get();
  context_.authorizer = &authorizer_;
  context_.stats = &stats_;
  context_.max_upload_bytes = options_.max_upload_bytes;
  int threads = options_.max_train_threads;
  if (threads <= 0) threads = static_cast<int>(std::thread::hardware_concurrency());
  context_.max_train_threads = std::max(threads, 1);
}

Server::~Server() { Shutdown(std::chrono::milliseconds(0)); }

void Server::Start() {
  options_.Check();
  if (!options_.data_dir.empty()) {
    std::error_code ec;
    if (std::filesystem::create_directories(options_.data_dir, ec)) {
      // Created here: owner only (the databases' files are 0600).
      std::filesystem::permissions(options_.data_dir, std::filesystem::perms::owner_all, ec);
    }
    if (ec || access(options_.data_dir.c_str(), W_OK) != 0) {
      throw Error(ErrorCode::kIo, "--data-dir " + options_.data_dir + ": not a writable directory" +
                                      (ec ? " (" + ec.message() + ")" : std::string()));
    }
    // Word ids in the files are checked against the vocabulary served now.
    const Vocabulary& served_at_start = *vocabulary_.Get()->vocabulary;
    const VocabularyWords served_words{served_at_start.checksum(),
                                       static_cast<std::uint32_t>(served_at_start.num_words())};
    for (const DatabaseRecoveryOutcome& outcome : databases_.Recover(served_words)) {
      if (!outcome.recovered) {
        spdlog::error("database '{}' is unavailable (its files are left as they are): {}",
                      outcome.name, outcome.error);
        continue;
      }
      const StoreRecovery& r = outcome.recovery;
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
      if (r.next_log) {
        spdlog::info(
            "database '{}': a compaction a crash interrupted was completed ({} records "
            "of its newer log segment replayed)",
            outcome.name, r.next_log->records);
      }
    }
  }
  if (!options_.data_dir.empty()) {
    const LogResourcesOptions& logs = databases_.resources()->logs()->options();
    spdlog::info(
        "place databases in {}: at most {} databases, {} entries each, {} log files open at "
        "once, {} sync thread(s), one compaction thread ({})",
        options_.data_dir, options_.max_databases, options_.store.max_entries, logs.max_open_files,
        logs.sync_threads, databases_.resources()->priority());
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
  // gRPC's own health service is not built from generated code: this links
  // grpc.health.v1's descriptor into the pool reflection answers from.
  (void)grpc::health::v1::HealthCheckRequest::descriptor();
  // Credentials (TLS files checked) before anything is bound.
  metadata_check_ = MetadataCheck{&authorizer_, &stats_, options_.access_log};
  std::shared_ptr<grpc::ServerCredentials> credentials = MakeCredentials(options_, metadata_check_);
  grpc::ServerBuilder builder;
  // gRPC sets SO_REUSEPORT by default: a second server on the port would
  // share it silently. Without it the bind fails.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddListeningPort(options_.listen, credentials, &port_);
  builder.SetMaxReceiveMessageSize(static_cast<int>(options_.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(options_.max_message_bytes));
  if (options_.access_log) {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
    creators.push_back(MakeAccessLogFactory());
    builder.experimental().SetInterceptorCreators(std::move(creators));
  }
  grpc::ResourceQuota quota("hbrb_server");
  quota.Resize(options_.max_transport_memory_bytes);
  if (options_.threads > 0) quota.SetMaxThreads(options_.threads);
  builder.SetResourceQuota(quota);
  vocabulary_service_ = MakeVocabularyService(context_);
  database_service_ = MakePlaceDatabaseService(context_);
  training_service_ = MakeTrainingService(context_);
  keyframe_service_ = MakeKeyFrameDatabaseService(context_);
  builder.RegisterService(vocabulary_service_.get());
  builder.RegisterService(database_service_.get());
  builder.RegisterService(training_service_.get());
  builder.RegisterService(keyframe_service_.get());
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || port_ == 0) {
    server_.reset();
    if (AddressInUse(options_.listen)) {
      throw Error(ErrorCode::kIo, "cannot listen on " + options_.listen +
                                      ": address in use (is another server running on it?)");
    }
    throw Error(ErrorCode::kIo, "cannot listen on " + options_.listen +
                                    " (address in use, or not an address of this machine?)");
  }
  if (!options_.metrics_listen.empty()) {
    try {
      metrics_ = std::make_unique<MetricsEndpoint>(options_.metrics_listen,
                                                   [this] { return RenderMetrics(); });
    } catch (...) {
      server_->Shutdown(std::chrono::system_clock::now());
      server_->Wait();
      server_.reset();
      throw;
    }
    const bool ipv6 = metrics_->host().find(':') != std::string::npos;
    spdlog::info("metrics on {}{}{}:{} (GET /metrics)", ipv6 ? "[" : "", metrics_->host(),
                 ipv6 ? "]" : "", metrics_->port());
    if (!IsLoopbackAddress(options_.metrics_listen)) {
      spdlog::warn(
          "metrics on {} beyond loopback: anyone who can reach it can read them "
          "(database names, call counts); the endpoint has no TLS or tokens",
          options_.metrics_listen);
    }
  }
  summary_thread_ = std::thread([this] { SummaryLoop(); });
}

std::string Server::RenderMetrics() const {
  PrometheusText out;
  WriteCallMetrics(stats_.calls, &out);

  const ServedVocabularyPtr served = vocabulary_.Get();
  char checksum[16];
  std::snprintf(checksum, sizeof(checksum), "%08x", served->vocabulary->checksum());
  out.Family("hbrb_vocabulary_info", "gauge",
             "The served vocabulary: 1, with its identity (checksum) as a label.");
  out.Sample("hbrb_vocabulary_info",
             {{"checksum", checksum}, {"format", FormatName(served->format)}}, 1);
  out.Family("hbrb_vocabulary_words", "gauge", "Words of the served vocabulary.");
  out.Sample("hbrb_vocabulary_words", {}, static_cast<double>(served->vocabulary->num_words()));

  const auto databases = databases_.List();
  out.Family("hbrb_databases", "gauge", "Place databases available.");
  out.Sample("hbrb_databases", {}, static_cast<double>(databases.size()));
  out.Family("hbrb_databases_unavailable", "gauge", "Place databases that failed recovery.");
  out.Sample("hbrb_databases_unavailable", {},
             static_cast<double>(databases_.Unavailable().size()));
  std::uint64_t total_entries = 0;
  for (const auto& [name, store] : databases) total_entries += store->size();
  out.Family("hbrb_database_entries_all", "gauge", "Entries of every place database together.");
  out.Sample("hbrb_database_entries_all", {}, static_cast<double>(total_entries));
  out.Family("hbrb_database_entries", "gauge",
             "Entries of one place database (the first " + std::to_string(kMaxDatabasesInMetrics) +
                 " by name).");
  for (std::size_t i = 0; i < databases.size() && i < kMaxDatabasesInMetrics; ++i) {
    out.Sample("hbrb_database_entries", {{"database", databases[i].first}},
               static_cast<double>(databases[i].second->size()));
  }

  if (const auto& resources = databases_.resources()) {
    out.Family("hbrb_background_compactions_total", "counter",
               "Compactions of the place databases (snapshot + new log) run by the background "
               "compaction thread.");
    out.Sample("hbrb_background_compactions_total", {},
               static_cast<double>(resources->compactions()));
    const LogResources& logs = *resources->logs();
    out.Family("hbrb_log_sync_seconds", "histogram",
               "Latency of each successful fdatasync of a database log (_count: the syncs).");
    out.Histogram<kSyncSecondsBounds>("hbrb_log_sync_seconds", {}, logs.sync_seconds());
    out.Family("hbrb_log_sync_batch_records", "histogram",
               "Records each successful fdatasync made durable (the group commit's batch).");
    out.Histogram<kSyncBatchBounds>("hbrb_log_sync_batch_records", {}, logs.sync_batch());
    out.Family("hbrb_log_sync_rounds_total", "counter", "Group-commit rounds of the sync threads.");
    out.Sample("hbrb_log_sync_rounds_total", {}, static_cast<double>(logs.sync_rounds()));
    out.Family("hbrb_log_open_files", "gauge", "Database log files open now.");
    out.Sample("hbrb_log_open_files", {}, static_cast<double>(logs.open_files()));
  }

  out.Family("hbrb_log_lines_dropped_total", "counter",
             "Log lines dropped because stdout was not read fast enough (the log's queue was "
             "full); 0 for a server without a log queue.");
  out.Sample("hbrb_log_lines_dropped_total", {}, static_cast<double>(DroppedLogLines()));

  std::map<JobState, std::uint64_t> jobs;
  for (JobState state : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded,
                         JobState::kFailed, JobState::kCancelled}) {
    jobs[state] = 0;
  }
  for (const TrainingJob& job : jobs_->List()) ++jobs[job.state];
  out.Family("hbrb_training_jobs", "gauge",
             "Training jobs the server knows (queued, running, and the finished ones it keeps), "
             "by state.");
  for (const auto& [state, count] : jobs) {
    out.Sample("hbrb_training_jobs", {{"state", proto::JobStateName(state)}},
               static_cast<double>(count));
  }
  out.Family("hbrb_training_jobs_ended_total", "counter",
             "Training jobs that ended since the start, by final state.");
  for (JobState state : {JobState::kSucceeded, JobState::kFailed, JobState::kCancelled}) {
    out.Sample("hbrb_training_jobs_ended_total", {{"state", proto::JobStateName(state)}},
               static_cast<double>(jobs_->ended(state)));
  }
  out.Family("hbrb_training_memory_bytes", "gauge", "Training data held now.");
  out.Sample("hbrb_training_memory_bytes", {}, static_cast<double>(jobs_->reserved_bytes()));
  return out.text();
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
  metrics_.reset();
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
