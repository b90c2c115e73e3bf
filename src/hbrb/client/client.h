// A C++ client of the hbrb.v1 services: deadlines, retries of idempotent
// calls, TLS and bearer tokens, descriptors from raw bytes or cv::Mat.
#pragma once

#include <grpcpp/support/status.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hbrb/client/client_options.h"
#include "hbrb/core/types.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/rpc/service_types.h"
#include "hbrb/util/error.h"

namespace cv {
class Mat;
}  // namespace cv

namespace grpc {
class Channel;
class ClientContext;
}  // namespace grpc

namespace hbrb::client {

// A failed call: the library error code, plus the gRPC status for callers that
// need it (exit codes, retries).
class RpcError : public Error {
 public:
  RpcError(const std::string& method, const grpc::Status& status);
  grpc::StatusCode status_code() const { return status_code_; }

 private:
  grpc::StatusCode status_code_;
};

// What the calls answer with: library types of hbrb/rpc/service_types.h,
// named here too for the client's users.
using hbrb::DatabaseInfo;
using hbrb::JobState;
using hbrb::QueryHit;
using hbrb::TrainingJob;
using hbrb::TrainingJobOptions;
using hbrb::TransformResult;
using hbrb::UnavailableDatabase;
using hbrb::VocabularyInfo;

// Descriptor bytes of a CV_8U matrix with 32 columns (one row per feature);
// throws Error (kInvalidArgument) otherwise.
std::vector<std::uint8_t> DescriptorsFromMat(const cv::Mat& descriptors);

// A vocabulary checksum from 8 hex digits (as Info prints it); throws Error
// (kInvalidArgument) otherwise.
std::uint32_t ParseChecksum(const std::string& text);

class Client {
 public:
  explicit Client(ClientOptions options);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const ClientOptions& options() const { return options_; }

  // True when the health service reports SERVING.
  bool Healthy();

  VocabularyInfo Info();
  TransformResult Transform(const std::uint8_t* descriptors, std::size_t n,
                            bool with_features = false, int levelsup = 0);
  // The bytes are sent as they are (a length that is not a multiple of 32 is
  // the server's to reject).
  TransformResult Transform(const std::vector<std::uint8_t>& descriptors,
                            bool with_features = false, int levelsup = 0);
  TransformResult Transform(const cv::Mat& descriptors, bool with_features = false,
                            int levelsup = 0);
  std::vector<TransformResult> TransformBatch(const std::vector<std::vector<std::uint8_t>>& images,
                                              bool with_features = false, int levelsup = 0);
  double Score(const BowVector& a, const BowVector& b,
               std::optional<ScoringType> scoring = std::nullopt);
  double ScoreDescriptors(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b,
                          std::optional<ScoringType> scoring = std::nullopt);

  DatabaseInfo CreateDatabase(const std::string& name);
  void DropDatabase(const std::string& name);
  // Available databases; those that failed recovery on the server go to
  // `unavailable` when given. With ClientOptions::shards, every shard is
  // asked and the answers merged (sorted by name); a shard that fails makes
  // the whole call fail with RpcError naming it: a fleet-wide list is
  // complete or not given.
  std::vector<DatabaseInfo> ListDatabases(std::vector<UnavailableDatabase>* unavailable = nullptr);
  DatabaseInfo GetDatabase(const std::string& name);
  EntryId AddEntry(const std::string& database, const std::vector<std::uint8_t>& descriptors,
                   const EntryMetadata& metadata = {});
  EntryId AddEntry(const std::string& database, const BowVector& bow,
                   const EntryMetadata& metadata = {});
  void EraseEntry(const std::string& database, EntryId entry);
  std::vector<QueryHit> Query(const std::string& database,
                              const std::vector<std::uint8_t>& descriptors,
                              const DatabaseQueryOptions& options = {}, bool with_metadata = false);
  std::vector<QueryHit> Query(const std::string& database, const BowVector& bow,
                              const DatabaseQueryOptions& options = {}, bool with_metadata = false);
  // Loop detection on the server's detector of `database`, adding the frame
  // to the database afterwards when `add` (which needs the write role). Every
  // field of `options` is sent, so the server uses exactly these values; a
  // change of options between calls starts a new sequence on the server (see
  // DetectLoop in hbrb.proto). Only query-only calls are retried (UNAVAILABLE).
  LoopResult DetectLoop(const std::string& database, const Frame& frame, bool add = true,
                        const LoopDetectorOptions& options = {});

  // Streams the images' descriptors (one message per `batch_images`) and
  // returns the job id. `progress` (optional) is told images sent so far.
  std::string UploadTraining(const TrainingJobOptions& options,
                             const std::vector<std::vector<std::uint8_t>>& images,
                             const std::function<void(std::size_t sent)>& progress = {},
                             std::size_t batch_images = 16);
  TrainingJob GetJob(const std::string& job_id);
  std::vector<TrainingJob> ListJobs();
  TrainingJob CancelJob(const std::string& job_id);
  // Calls `update` for each status until the job ends; returns the last one.
  // Not bound by the per-call deadline.
  TrainingJob WatchJob(const std::string& job_id,
                       const std::function<void(const TrainingJob&)>& update = {});
  // The job's (empty: the served) vocabulary as a file in `format`.
  std::vector<std::uint8_t> DownloadVocabulary(const std::string& job_id, VocabularyFormat format);
  VocabularyInfo ActivateVocabulary(const std::string& job_id);

  // The vocabulary every later call expects (sent as x-hbrb-vocabulary; Info
  // never sends it); nullopt = none. Thread-safe.
  void ExpectVocabulary(std::optional<std::uint32_t> checksum);
  std::optional<std::uint32_t> expected_vocabulary() const;

  // Which of the configured servers a call goes to.
  enum class Route { kVocabulary, kDatabases, kTraining };
  // The channel of `route`: `retried` is the one whose service config
  // retries calls on UNAVAILABLE (for idempotent calls only).
  std::shared_ptr<grpc::Channel> channel(Route route = Route::kVocabulary,
                                         bool retried = true) const;

  // Runs one call of a stub made on channel(): this client's deadline, token
  // and expected vocabulary, plus `database` as x-hbrb-database metadata when
  // it is not empty (a database call); throws RpcError naming `method` when
  // it fails. Whether it is retried is the channel's (channel(route, true)
  // retries, channel(route, false) never).
  void Call(const char* method, const std::function<grpc::Status(grpc::ClientContext&)>& call,
            const std::string& database = std::string());

 private:
  friend class TransformSession;
  struct Channels;
  struct Stubs;
  ClientOptions options_;
  std::unique_ptr<Stubs> stubs_;
};

// One TransformStream call kept open for a sequence of transforms (a robot's
// frames): each Transform sends one message and waits for its answer, so a
// frame does not pay for the setup of a call of its own (BM_Transform1000Stream
// against BM_Transform1000 in service_bench). The stream carries the client's
// token and expected vocabulary (a stream opened before ExpectVocabulary
// changed it is closed and opened again); ClientOptions::deadline bounds each
// answer, not the stream. A failure throws as Client::Transform
// does (RpcError, VocabularyChangedError; DEADLINE_EXCEEDED for an answer that
// does not come in time) and ends the stream: the next Transform opens a new
// one. The opening of a stream is retried as unary calls are
// (ClientOptions::max_attempts); a stream that ends UNAVAILABLE after earlier
// answers (the server restarting, the connection lost) is opened again once
// and the message sent on the new one, all within one deadline. One thread
// at a time; the Client outlives the session.
class TransformSession {
 public:
  explicit TransformSession(Client& client);
  ~TransformSession();  // Close(), errors ignored.
  TransformSession(const TransformSession&) = delete;
  TransformSession& operator=(const TransformSession&) = delete;

  TransformResult Transform(const std::vector<std::uint8_t>& descriptors,
                            bool with_features = false, int levelsup = 0);
  TransformResult Transform(const cv::Mat& descriptors, bool with_features = false,
                            int levelsup = 0);
  // Ends the open stream, if any: the server's end of it within the deadline,
  // else it is cancelled. Throws RpcError when the server ends it with an error.
  void Close();
  // Whether a stream is open (the next Transform reuses it).
  bool open() const { return stream_ != nullptr; }

 private:
  class Stream;
  Client& client_;
  std::unique_ptr<Stream> stream_;
};

}  // namespace hbrb::client
