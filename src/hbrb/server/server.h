// hbrb_server as a library: the gRPC services over a served vocabulary, place
// databases and training jobs, started on a socket.
#pragma once

#include <grpcpp/server.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "hbrb/server/auth.h"
#include "hbrb/server/database_registry.h"
#include "hbrb/server/job_manager.h"
#include "hbrb/server/metrics.h"
#include "hbrb/server/served_vocabulary.h"

namespace grpc {
class ServerContextBase;
}  // namespace grpc

namespace hbrb::server {

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";     // host:port; port 0 picks a free one.
  int threads = 0;                            // Cap on gRPC threads; 0 = gRPC's default.
  std::size_t max_message_bytes = 64u << 20;  // Largest message received or sent.
  // gRPC's memory quota: what its transport may hold at once for the calls of
  // every client (messages being received or sent). Beyond it gRPC refuses
  // calls RESOURCE_EXHAUSTED (or closes a connection to reclaim memory), so
  // that no number of concurrent large requests exhausts the machine; a
  // call's parsed request and answer come on top. At least twice
  // max_message_bytes, so that a largest request alone is always served.
  std::size_t max_transport_memory_bytes = std::size_t{1} << 30;
  std::size_t max_upload_bytes = 1u << 30;  // Largest training upload: descriptor bytes plus
                                            // kUploadImageOverheadBytes per image.
  // Largest TrainOptions.threads a client may ask for (larger: INVALID_ARGUMENT);
  // 0 = the machine's hardware threads (at least 1).
  int max_train_threads = 0;
  std::string data_dir;                       // Durable databases; empty = memory only.
  PlaceStoreOptions store;                    // Every database's limits, sync and compaction.
  LogResourcesOptions logs;                   // Log threads and open log files, all databases.
  std::size_t max_databases = 1000;           // Databases at most (CreateDatabase beyond:
                                              // RESOURCE_EXHAUSTED).
  std::string tls_cert;                       // PEM server certificate file; empty = no TLS.
  std::string tls_key;                        // PEM private key file of tls_cert.
  std::string tls_client_ca;                  // PEM CA file; set = clients need a certificate.
  std::optional<TokenTable> tokens;           // Bearer tokens; nullopt = no authorisation.
  JobManagerOptions jobs;                     // Training queue and memory cap.
  std::chrono::seconds summary_interval{60};  // Period of the info-level request summary.
  bool access_log = true;                     // One info-level line per finished call
                                              // (access_log.h).
  // HOST:PORT of the Prometheus endpoint (GET /metrics); empty = none; port 0
  // picks a free one (metrics_port()).
  std::string metrics_listen;
  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

// Request counters, for the periodic summary and the metrics endpoint.
struct ServerStats {
  std::atomic<std::uint64_t> requests{0};     // Calls finished.
  std::atomic<std::uint64_t> errors{0};       // Calls finished with a non-OK status.
  std::atomic<std::uint64_t> busy_micros{0};  // Summed handler time of unary calls.
  CallCounters calls;                         // Per method and status, with latencies.

  // Counts a finished call (`method` as the handler names it, `elapsed` since
  // it started). The access line is written by the access log's interceptor.
  void Record(const char* method, const grpc::ServerContextBase& context,
              const grpc::Status& status, std::chrono::steady_clock::duration elapsed);
};

// What the token check at the metadata stage needs (server.cc); it lives as
// long as the Server.
struct MetadataCheck {
  const Authorizer* authorizer = nullptr;  // The token table.
  ServerStats* stats = nullptr;            // Counts the calls it refuses.
  bool access_log = true;                  // Logs them.
};

// Everything the services share.
struct ServiceContext {
  VocabularyHolder* vocabulary = nullptr;   // Served vocabulary.
  DatabaseRegistry* databases = nullptr;    // Place databases.
  JobManager* jobs = nullptr;               // Training jobs.
  const Authorizer* authorizer = nullptr;   // Token checks.
  ServerStats* stats = nullptr;             // Counters.
  std::size_t max_upload_bytes = 1u << 30;  // Training upload limit.
  int max_train_threads = 1;                // Cap on TrainOptions.threads.
};

// What one uploaded image costs beyond its descriptor bytes (its offset and
// name in the training set, the parsed message's string), counted against
// --max-upload-mb and --train-memory-mb: empty images are not free.
inline constexpr std::size_t kUploadImageOverheadBytes = 64;

// Place databases named one by one in the metrics at most (the rest are in
// the totals): a bounded number of series whatever the number of databases.
inline constexpr std::size_t kMaxDatabasesInMetrics = 1000;

class Server {
 public:
  // `trainer` may be empty: training uploads then fail with UNIMPLEMENTED.
  Server(ServedVocabularyPtr vocabulary, ServerOptions options, TrainerFunction trainer);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Recovers the databases of data_dir, binds and starts serving. Throws
  // Error (kIo when the address cannot be bound, "address in use" when
  // another process listens on it: SO_REUSEPORT is off; kNotFound/kIo/
  // kInvalidArgument naming the TLS file that is missing, empty or not PEM).
  void Start();
  // The bound port (after Start).
  int port() const { return port_; }
  // The bound port of the metrics endpoint (after Start); 0 without one.
  int metrics_port() const { return metrics_ == nullptr ? 0 : metrics_->port(); }
  // The Prometheus text exposition of the server's counters and state.
  std::string RenderMetrics() const;
  // Stops accepting calls, lets running ones finish until `grace` ends (then
  // cancels them), compacts the databases of data_dir. Idempotent.
  void Shutdown(std::chrono::milliseconds grace = std::chrono::milliseconds(5000));
  // Blocks until Shutdown has completed.
  void Wait();

  VocabularyHolder& vocabulary() { return vocabulary_; }
  DatabaseRegistry& databases() { return databases_; }
  JobManager& jobs() { return *jobs_; }
  const ServerStats& stats() const { return stats_; }

 private:
  void SummaryLoop();

  ServerOptions options_;
  VocabularyHolder vocabulary_;
  DatabaseRegistry databases_;
  std::unique_ptr<JobManager> jobs_;
  Authorizer authorizer_;
  ServerStats stats_;
  MetadataCheck metadata_check_;
  ServiceContext context_;
  std::unique_ptr<grpc::Service> vocabulary_service_;
  std::unique_ptr<grpc::Service> database_service_;
  std::unique_ptr<grpc::Service> training_service_;
  std::unique_ptr<grpc::Service> keyframe_service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MetricsEndpoint> metrics_;
  int port_ = 0;
  std::mutex mutex_;
  std::condition_variable state_changed_;
  bool shut_down_ = false;
  bool stopping_summary_ = false;
  std::thread summary_thread_;
};

// Is `listen` (host:port) an address reachable only from this machine?
bool IsLoopbackAddress(const std::string& listen);

}  // namespace hbrb::server
