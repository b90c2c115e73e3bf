#include "hbrb/client/client.h"

#include <arpa/inet.h>
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <mutex>
#include <opencv2/core/mat.hpp>

#include "grpc/health/v1/health.grpc.pb.h"
#include "hbrb/client/connection.h"
#include "hbrb/features/opencv.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/rpc/metadata.h"
#include "hbrb/rpc/status_name.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::client {
namespace {

std::string ReadText(const std::string& path) {
  const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace

RpcError::RpcError(const std::string& method, const grpc::Status& status)
    : Error(proto::ErrorCodeFromStatus(status.error_code()),
            method + ": " + status.error_message() + " [" +
                proto::StatusCodeName(status.error_code()) + "]"),
      status_code_(status.error_code()) {}

std::vector<std::uint8_t> DescriptorsFromMat(const cv::Mat& descriptors) {
  return PackDescriptors(descriptors);
}

namespace {

// The gRPC target of one ClientOptions address (see client_options.h), or
// an Error (kInvalidArgument) naming `field`.
std::string ChannelTarget(const std::string& address, const std::string& field) {
  const auto fail = [&](const std::string& why) {
    throw Error(ErrorCode::kInvalidArgument, "client options: " + field + ": " + why);
  };
  if (address.empty()) fail("empty (give host:port)");
  // One address, or a gRPC target (whose scheme says how to read the rest).
  if (address.find(',') == std::string::npos || address.compare(0, 5, "ipv4:") == 0 ||
      address.compare(0, 5, "ipv6:") == 0 || address.find("://") != std::string::npos) {
    return address;
  }
  // A list of IP literals: gRPC's ipv4: or ipv6: target.
  std::string family;
  std::string target;
  std::size_t start = 0;
  while (start <= address.size()) {
    std::size_t end = address.find(',', start);
    if (end == std::string::npos) end = address.size();
    std::string one = address.substr(start, end - start);
    while (!one.empty() && one.front() == ' ') one.erase(one.begin());
    while (!one.empty() && one.back() == ' ') one.pop_back();
    const std::size_t port = one.rfind(':');
    if (one.empty() || port == std::string::npos || port + 1 == one.size()) {
      fail("'" + one + "' in the list is not IP:PORT");
    }
    const std::string host = one.substr(0, port);
    std::string this_family;
    std::array<unsigned char, 16> bytes{};
    if (inet_pton(AF_INET, host.c_str(), bytes.data()) == 1) {
      this_family = "ipv4";
    } else if (host.size() > 2 && host.front() == '[' && host.back() == ']' &&
               inet_pton(AF_INET6, host.substr(1, host.size() - 2).c_str(), bytes.data()) == 1) {
      this_family = "ipv6";
    } else {
      fail("'" + host +
           "' in the list is not an IP address (a list holds IP literals; for a host name "
           "with several addresses give it alone, or as dns:///name:port)");
    }
    for (char c : one.substr(port + 1)) {
      if (c < '0' || c > '9') fail("'" + one + "': the port is not a number");
    }
    if (!family.empty() && family != this_family) fail("mixes IPv4 and IPv6 addresses");
    family = this_family;
    target += (target.empty() ? "" : ",") + one;
    start = end + 1;
  }
  return family + ":" + target;
}

// The service config of a channel: round-robin over every address, and for
// the retried channel a retry policy on UNAVAILABLE.
std::string ServiceConfig(const ClientOptions& options, bool retried) {
  std::string config = R"({"loadBalancingConfig":[{"round_robin":{}}])";
  if (retried && options.max_attempts > 1) {
    const double backoff = std::max<double>(options.retry_backoff.count(), 1) / 1000.0;
    char policy[640];
    std::snprintf(policy, sizeof(policy),
                  R"(,"methodConfig":[{"name":[{"service":"hbrb.v1.VocabularyService"},)"
                  R"({"service":"hbrb.v1.PlaceDatabaseService"},)"
                  R"({"service":"hbrb.v1.TrainingService"},)"
                  R"({"service":"hbrb.v1.KeyFrameDatabaseService"},)"
                  R"({"service":"grpc.health.v1.Health"}],)"
                  R"("retryPolicy":{"maxAttempts":%d,"initialBackoff":"%.3fs",)"
                  R"("maxBackoff":"%.3fs","backoffMultiplier":2,)"
                  R"("retryableStatusCodes":["UNAVAILABLE"]}}])",
                  options.max_attempts, backoff, std::max(backoff, 5.0));
    config += policy;
  }
  return config + "}";
}

}  // namespace

// The two channels to one address: calls that may be repeated go on the
// retried one, calls that change state on the other.
struct Client::Channels {
  std::shared_ptr<grpc::Channel> retried;
  std::shared_ptr<grpc::Channel> once;
};

struct Client::Stubs {
  Channels vocabulary_channels;
  Channels database_channels;
  Channels training_channels;
  std::unique_ptr<v1::VocabularyService::Stub> vocabulary;  // Every call idempotent.
  std::unique_ptr<v1::PlaceDatabaseService::Stub> databases;
  std::unique_ptr<v1::PlaceDatabaseService::Stub> databases_once;
  std::unique_ptr<v1::TrainingService::Stub> training;
  std::unique_ptr<v1::TrainingService::Stub> training_once;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;
  // ClientOptions::shards, each with its stub.
  std::vector<std::pair<std::string, std::unique_ptr<v1::PlaceDatabaseService::Stub>>> shards;
  // Bit 32 set: the low 32 bits are the expected vocabulary.
  std::atomic<std::uint64_t> expected{0};

  const Channels& ChannelsOf(Route route) const {
    switch (route) {
      case Route::kDatabases:
        return database_channels;
      case Route::kTraining:
        return training_channels;
      case Route::kVocabulary:
        break;
    }
    return vocabulary_channels;
  }

  // Sets a call's metadata: this client's token, `database` as x-hbrb-database
  // when it is not empty and, when `with_expected`, the expected vocabulary.
  // Returns what the call expects (bit 32 set: the low 32 bits), 0 for none.
  std::uint64_t Prepare(const ClientOptions& options, grpc::ClientContext& context,
                        const std::string& database, bool with_expected) const {
    context.set_wait_for_ready(options.wait_for_ready);
    if (!options.token.empty()) context.AddMetadata("authorization", "Bearer " + options.token);
    if (!database.empty()) context.AddMetadata(proto::kDatabaseKey, database);
    const std::uint64_t expected_now = with_expected ? ExpectedToSend() : 0;
    if (expected_now == 0) return 0;
    context.AddMetadata(proto::kExpectedVocabularyKey,
                        proto::ChecksumHex(static_cast<std::uint32_t>(expected_now)));
    return expected_now;
  }

  // The error of a failed call that expected `sent_expected` (see Prepare):
  // VocabularyChangedError when the server serves another vocabulary, else
  // RpcError naming `method`.
  [[noreturn]] static void Throw(const char* method, const grpc::Status& status,
                                 std::uint64_t sent_expected) {
    if (sent_expected != 0 && status.error_code() == grpc::StatusCode::FAILED_PRECONDITION) {
      if (const auto served = proto::ServedChecksumOfMismatch(status.error_message())) {
        throw VocabularyChangedError(static_cast<std::uint32_t>(sent_expected), *served, method);
      }
    }
    throw RpcError(method, status);
  }

  // What Prepare(..., with_expected = true) would return now.
  std::uint64_t ExpectedToSend() const {
    const std::uint64_t expected_now = expected.load(std::memory_order_acquire);
    return (expected_now >> 32) == 0 ? 0 : expected_now;
  }

  // Runs one call (gRPC retries it when the channel's policy says so).
  template <typename Call>
  void Run(const ClientOptions& options, const char* method, Call&& call,
           const std::string& database = std::string(), bool with_deadline = true,
           bool with_expected = true) {
    grpc::ClientContext context;
    if (with_deadline) context.set_deadline(std::chrono::system_clock::now() + options.deadline);
    const std::uint64_t sent_expected = Prepare(options, context, database, with_expected);
    const grpc::Status status = call(context);
    if (!status.ok()) Throw(method, status, sent_expected);
  }
};

Client::Client(ClientOptions options) : options_(std::move(options)), stubs_(new Stubs) {
  options_.Check();
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  if (options_.tls) {
    grpc::SslCredentialsOptions ssl;
    if (!options_.tls_ca.empty()) ssl.pem_root_certs = ReadText(options_.tls_ca);
    if (!options_.tls_cert.empty()) ssl.pem_cert_chain = ReadText(options_.tls_cert);
    if (!options_.tls_key.empty()) ssl.pem_private_key = ReadText(options_.tls_key);
    credentials = grpc::SslCredentials(ssl);
  } else {
    credentials = grpc::InsecureChannelCredentials();
  }
  const auto make_channel = [&](const std::string& address, const std::string& field,
                                bool retried) {
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(static_cast<int>(options_.max_message_bytes));
    arguments.SetMaxSendMessageSize(static_cast<int>(options_.max_message_bytes));
    if (!options_.tls_server_name.empty()) {
      arguments.SetSslTargetNameOverride(options_.tls_server_name);
    }
    arguments.SetServiceConfigJSON(ServiceConfig(options_, retried));
    // gRPC's default first reconnect waits 1 s, longer than a few retries
    // of retry_backoff: the retries would all fail on a channel still
    // waiting to reconnect to a server that is back.
    const std::int64_t max_reconnect = options_.max_reconnect_backoff.count();
    arguments.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS,
                     static_cast<int>(std::clamp<std::int64_t>(options_.retry_backoff.count(), 1,
                                                               max_reconnect)));
    arguments.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, static_cast<int>(max_reconnect));
    return grpc::CreateCustomChannel(ChannelTarget(address, field), credentials, arguments);
  };
  const auto make_channels = [&](const std::string& address, const std::string& field) {
    return Channels{make_channel(address, field, true), make_channel(address, field, false)};
  };
  stubs_->vocabulary_channels = make_channels(options_.server, "server");
  stubs_->database_channels = options_.database_server.empty()
                                  ? stubs_->vocabulary_channels
                                  : make_channels(options_.database_server, "database_server");
  stubs_->training_channels = options_.training_server.empty()
                                  ? stubs_->vocabulary_channels
                                  : make_channels(options_.training_server, "training_server");
  stubs_->vocabulary = v1::VocabularyService::NewStub(stubs_->vocabulary_channels.retried);
  stubs_->databases = v1::PlaceDatabaseService::NewStub(stubs_->database_channels.retried);
  stubs_->databases_once = v1::PlaceDatabaseService::NewStub(stubs_->database_channels.once);
  stubs_->training = v1::TrainingService::NewStub(stubs_->training_channels.retried);
  stubs_->training_once = v1::TrainingService::NewStub(stubs_->training_channels.once);
  stubs_->health = grpc::health::v1::Health::NewStub(stubs_->vocabulary_channels.retried);
  if (!options_.expected_vocabulary.empty()) {
    ExpectVocabulary(ParseChecksum(options_.expected_vocabulary));
  }
  for (std::size_t i = 0; i < options_.shards.size(); ++i) {
    stubs_->shards.emplace_back(
        options_.shards[i], v1::PlaceDatabaseService::NewStub(make_channel(
                                options_.shards[i], "shards[" + std::to_string(i) + "]", true)));
  }
}

Client::~Client() = default;

void Client::ExpectVocabulary(std::optional<std::uint32_t> checksum) {
  stubs_->expected.store(checksum ? (std::uint64_t{1} << 32) | *checksum : 0,
                         std::memory_order_release);
}

std::optional<std::uint32_t> Client::expected_vocabulary() const {
  const std::uint64_t expected = stubs_->expected.load(std::memory_order_acquire);
  if ((expected >> 32) == 0) return std::nullopt;
  return static_cast<std::uint32_t>(expected);
}

std::shared_ptr<grpc::Channel> Client::channel(Route route, bool retried) const {
  const Channels& channels = stubs_->ChannelsOf(route);
  return retried ? channels.retried : channels.once;
}

void Client::Call(const char* method, const std::function<grpc::Status(grpc::ClientContext&)>& call,
                  const std::string& database) {
  stubs_->Run(options_, method, call, database);
}

std::uint32_t ParseChecksum(const std::string& text) {
  const std::optional<std::uint32_t> checksum = proto::ParseChecksumHex(text);
  if (!checksum) {
    throw Error(ErrorCode::kInvalidArgument, "client options: expected_vocabulary: '" + text +
                                                 "' is not a checksum of 8 hex digits");
  }
  return *checksum;
}

void ClientOptions::Check() const {
  const auto fail = [](const std::string& message) {
    throw Error(ErrorCode::kInvalidArgument, "client options: " + message);
  };
  ChannelTarget(server, "server");
  if (!database_server.empty()) ChannelTarget(database_server, "database_server");
  if (!training_server.empty()) ChannelTarget(training_server, "training_server");
  for (std::size_t i = 0; i < shards.size(); ++i) {
    ChannelTarget(shards[i], "shards[" + std::to_string(i) + "]");
  }
  if (!expected_vocabulary.empty()) ParseChecksum(expected_vocabulary);
  if (deadline.count() < 1) fail("deadline: below 1 ms");
  if (max_attempts < 1 || max_attempts > 5) {
    fail("max_attempts: " + std::to_string(max_attempts) + " (must be 1 to 5)");
  }
  if (retry_backoff.count() < 0 || retry_backoff > std::chrono::seconds(60)) {
    fail("retry_backoff: " + std::to_string(retry_backoff.count()) + " ms (must be 0 to 60000 ms)");
  }
  if (max_reconnect_backoff.count() < 1 || max_reconnect_backoff > std::chrono::seconds(120)) {
    fail("max_reconnect_backoff: " + std::to_string(max_reconnect_backoff.count()) +
         " ms (must be 1 to 120000 ms)");
  }
  if (!tls &&
      (!tls_ca.empty() || !tls_cert.empty() || !tls_key.empty() || !tls_server_name.empty())) {
    fail("tls_ca, tls_cert, tls_key and tls_server_name need tls");
  }
  if (tls_cert.empty() != tls_key.empty()) fail("tls_cert and tls_key go together");
  if (max_message_bytes < 4096 || max_message_bytes > 0x7fffffffu) {
    fail("max_message_bytes: " + std::to_string(max_message_bytes) +
         " (must be 4096 to 2147483647)");
  }
}

bool Client::Healthy() {
  grpc::health::v1::HealthCheckRequest request;
  grpc::health::v1::HealthCheckResponse response;
  stubs_->Run(options_, "Health.Check", [&](grpc::ClientContext& context) {
    return stubs_->health->Check(&context, request, &response);
  });
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

VocabularyInfo Client::Info() {
  v1::InfoRequest request;
  v1::InfoResponse response;
  stubs_->Run(
      options_, "Info",
      [&](grpc::ClientContext& context) {
        return stubs_->vocabulary->Info(&context, request, &response);
      },
      /*database=*/std::string(), /*with_deadline=*/true, /*with_expected=*/false);
  return proto::FromProto(response);
}

TransformResult Client::Transform(const std::uint8_t* descriptors, std::size_t n,
                                  bool with_features, int levelsup) {
  return Transform(std::vector<std::uint8_t>(descriptors, descriptors + n * kDescriptorBytes),
                   with_features, levelsup);
}

namespace {

// The request of one transform, unary or a message of a stream.
v1::TransformRequest TransformRequestOf(const std::vector<std::uint8_t>& descriptors,
                                        bool with_features, int levelsup) {
  v1::TransformRequest request;
  request.set_descriptors(descriptors.data(), descriptors.size());
  request.set_with_features(with_features);
  request.set_levelsup(static_cast<std::uint32_t>(levelsup));
  return request;
}

}  // namespace

TransformResult Client::Transform(const std::vector<std::uint8_t>& descriptors, bool with_features,
                                  int levelsup) {
  const v1::TransformRequest request = TransformRequestOf(descriptors, with_features, levelsup);
  v1::TransformResponse response;
  stubs_->Run(options_, "Transform", [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->Transform(&context, request, &response);
  });
  return proto::FromProto(response);
}

TransformResult Client::Transform(const cv::Mat& descriptors, bool with_features, int levelsup) {
  return Transform(DescriptorsFromMat(descriptors), with_features, levelsup);
}

std::vector<TransformResult> Client::TransformBatch(
    const std::vector<std::vector<std::uint8_t>>& images, bool with_features, int levelsup) {
  v1::TransformBatchRequest request;
  for (const auto& image : images) {
    v1::TransformRequest* one = request.add_images();
    one->set_descriptors(image.data(), image.size());
    one->set_with_features(with_features);
    one->set_levelsup(static_cast<std::uint32_t>(levelsup));
  }
  v1::TransformBatchResponse response;
  stubs_->Run(options_, "TransformBatch", [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->TransformBatch(&context, request, &response);
  });
  std::vector<TransformResult> results;
  for (const auto& one : response.results()) results.push_back(proto::FromProto(one));
  return results;
}

double Client::Score(const BowVector& a, const BowVector& b, std::optional<ScoringType> scoring) {
  v1::ScoreRequest request;
  proto::ToProto(a, request.mutable_a()->mutable_bow());
  proto::ToProto(b, request.mutable_b()->mutable_bow());
  if (scoring.has_value()) request.set_scoring(proto::ToProto(*scoring));
  v1::ScoreResponse response;
  stubs_->Run(options_, "Score", [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->Score(&context, request, &response);
  });
  return response.score();
}

double Client::ScoreDescriptors(const std::vector<std::uint8_t>& a,
                                const std::vector<std::uint8_t>& b,
                                std::optional<ScoringType> scoring) {
  v1::ScoreRequest request;
  request.mutable_a()->set_descriptors(a.data(), a.size());
  request.mutable_b()->set_descriptors(b.data(), b.size());
  if (scoring.has_value()) request.set_scoring(proto::ToProto(*scoring));
  v1::ScoreResponse response;
  stubs_->Run(options_, "Score", [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->Score(&context, request, &response);
  });
  return response.score();
}

DatabaseInfo Client::CreateDatabase(const std::string& name) {
  v1::CreateDatabaseRequest request;
  request.set_name(name);
  v1::DatabaseInfo response;
  stubs_->Run(
      options_, "CreateDatabase",
      [&](grpc::ClientContext& context) {
        return stubs_->databases_once->CreateDatabase(&context, request, &response);
      },
      name);
  return proto::FromProto(response);
}

void Client::DropDatabase(const std::string& name) {
  v1::DropDatabaseRequest request;
  request.set_name(name);
  v1::DropDatabaseResponse response;
  stubs_->Run(
      options_, "DropDatabase",
      [&](grpc::ClientContext& context) {
        return stubs_->databases_once->DropDatabase(&context, request, &response);
      },
      name);
}

std::vector<DatabaseInfo> Client::ListDatabases(std::vector<UnavailableDatabase>* unavailable) {
  const v1::ListDatabasesRequest request;
  std::vector<v1::ListDatabasesResponse> responses;
  if (stubs_->shards.empty()) {
    stubs_->Run(options_, "ListDatabases", [&](grpc::ClientContext& context) {
      return stubs_->databases->ListDatabases(&context, request, &responses.emplace_back());
    });
  } else {
    for (const auto& shard : stubs_->shards) {
      const std::string method = "ListDatabases on shard " + shard.first;
      stubs_->Run(options_, method.c_str(), [&](grpc::ClientContext& context) {
        return shard.second->ListDatabases(&context, request, &responses.emplace_back());
      });
    }
  }
  if (unavailable != nullptr) {
    unavailable->clear();
    for (const auto& response : responses) {
      for (const auto& database : response.unavailable()) {
        unavailable->push_back(proto::FromProto(database));
      }
    }
  }
  std::vector<DatabaseInfo> databases;
  for (const auto& response : responses) {
    for (const auto& database : response.databases()) {
      databases.push_back(proto::FromProto(database));
    }
  }
  if (responses.size() > 1) {
    std::sort(databases.begin(), databases.end(),
              [](const DatabaseInfo& a, const DatabaseInfo& b) { return a.name < b.name; });
  }
  return databases;
}

DatabaseInfo Client::GetDatabase(const std::string& name) {
  v1::GetDatabaseRequest request;
  request.set_name(name);
  v1::DatabaseInfo response;
  stubs_->Run(
      options_, "GetDatabase",
      [&](grpc::ClientContext& context) {
        return stubs_->databases->GetDatabase(&context, request, &response);
      },
      name);
  return proto::FromProto(response);
}

namespace {
void SetMetadata(const EntryMetadata& metadata, v1::AddEntryRequest* request) {
  request->set_metadata(metadata.data);
  request->set_timestamp(metadata.timestamp);
}
}  // namespace

EntryId Client::AddEntry(const std::string& database, const std::vector<std::uint8_t>& descriptors,
                         const EntryMetadata& metadata) {
  v1::AddEntryRequest request;
  request.set_database(database);
  request.set_descriptors(descriptors.data(), descriptors.size());
  SetMetadata(metadata, &request);
  v1::AddEntryResponse response;
  stubs_->Run(
      options_, "AddEntry",
      [&](grpc::ClientContext& context) {
        return stubs_->databases_once->AddEntry(&context, request, &response);
      },
      database);
  return response.entry_id();
}

EntryId Client::AddEntry(const std::string& database, const BowVector& bow,
                         const EntryMetadata& metadata) {
  v1::AddEntryRequest request;
  request.set_database(database);
  proto::ToProto(bow, request.mutable_bow());
  SetMetadata(metadata, &request);
  v1::AddEntryResponse response;
  stubs_->Run(
      options_, "AddEntry",
      [&](grpc::ClientContext& context) {
        return stubs_->databases_once->AddEntry(&context, request, &response);
      },
      database);
  return response.entry_id();
}

void Client::EraseEntry(const std::string& database, EntryId entry) {
  v1::EraseEntryRequest request;
  request.set_database(database);
  request.set_entry_id(entry);
  v1::EraseEntryResponse response;
  stubs_->Run(
      options_, "EraseEntry",
      [&](grpc::ClientContext& context) {
        return stubs_->databases_once->EraseEntry(&context, request, &response);
      },
      database);
}

namespace {
std::vector<QueryHit> Hits(const v1::QueryResponse& response) {
  std::vector<QueryHit> hits;
  for (const auto& result : response.results()) hits.push_back(proto::FromProto(result));
  return hits;
}
}  // namespace

std::vector<QueryHit> Client::Query(const std::string& database,
                                    const std::vector<std::uint8_t>& descriptors,
                                    const DatabaseQueryOptions& options, bool with_metadata) {
  if (options.max_id.has_value() && *options.max_id == 0) return {};  // No id is below 0.
  v1::QueryRequest request;
  request.set_database(database);
  request.set_descriptors(descriptors.data(), descriptors.size());
  proto::ToProto(options, with_metadata, &request);  // A max_id of 0 never gets here.
  v1::QueryResponse response;
  stubs_->Run(
      options_, "Query",
      [&](grpc::ClientContext& context) {
        return stubs_->databases->Query(&context, request, &response);
      },
      database);
  return Hits(response);
}

std::vector<QueryHit> Client::Query(const std::string& database, const BowVector& bow,
                                    const DatabaseQueryOptions& options, bool with_metadata) {
  if (options.max_id.has_value() && *options.max_id == 0) return {};  // No id is below 0.
  v1::QueryRequest request;
  request.set_database(database);
  proto::ToProto(bow, request.mutable_bow());
  proto::ToProto(options, with_metadata, &request);  // A max_id of 0 never gets here.
  v1::QueryResponse response;
  stubs_->Run(
      options_, "Query",
      [&](grpc::ClientContext& context) {
        return stubs_->databases->Query(&context, request, &response);
      },
      database);
  return Hits(response);
}

LoopResult Client::DetectLoop(const std::string& database, const Frame& frame, bool add,
                              const LoopDetectorOptions& options) {
  v1::DetectLoopRequest request;
  request.set_database(database);
  proto::ToProto(frame, request.mutable_frame());
  request.set_query_only(!add);
  proto::ToProto(options, request.mutable_options());
  v1::DetectLoopResponse response;
  stubs_->Run(
      options_, "DetectLoop",
      [&](grpc::ClientContext& context) {
        return (add ? stubs_->databases_once : stubs_->databases)
            ->DetectLoop(&context, request, &response);
      },
      database);
  return proto::FromProto(response);
}

std::string Client::UploadTraining(const TrainingJobOptions& options,
                                   const std::vector<std::vector<std::uint8_t>>& images,
                                   const std::function<void(std::size_t sent)>& progress,
                                   std::size_t batch_images) {
  v1::UploadTrainingResponse response;
  v1::TrainOptions wire_options;
  proto::ToProto(options, &wire_options);
  batch_images = std::max<std::size_t>(batch_images, 1);
  stubs_->Run(
      options_, "UploadTraining",
      [&](grpc::ClientContext& context) {
        auto writer = stubs_->training_once->UploadTraining(&context, &response);
        v1::UploadTrainingRequest message;
        *message.mutable_options() = wire_options;
        std::size_t sent = 0;
        bool open = true;
        do {
          const std::size_t end = std::min(images.size(), sent + batch_images);
          for (; sent < end; ++sent) message.add_images(images[sent].data(), images[sent].size());
          open = writer->Write(message);
          if (open && progress) progress(sent);
          message.Clear();
        } while (open && sent < images.size());
        if (open) writer->WritesDone();
        return writer->Finish();
      },
      /*database=*/std::string(), /*with_deadline=*/false);
  return response.job_id();
}

TrainingJob Client::GetJob(const std::string& job_id) {
  v1::JobRequest request;
  request.set_job_id(job_id);
  v1::JobStatus response;
  stubs_->Run(options_, "GetJob", [&](grpc::ClientContext& context) {
    return stubs_->training->GetJob(&context, request, &response);
  });
  return proto::FromProto(response);
}

std::vector<TrainingJob> Client::ListJobs() {
  v1::ListJobsRequest request;
  v1::ListJobsResponse response;
  stubs_->Run(options_, "ListJobs", [&](grpc::ClientContext& context) {
    return stubs_->training->ListJobs(&context, request, &response);
  });
  std::vector<TrainingJob> jobs;
  for (const auto& job : response.jobs()) jobs.push_back(proto::FromProto(job));
  return jobs;
}

TrainingJob Client::CancelJob(const std::string& job_id) {
  v1::JobRequest request;
  request.set_job_id(job_id);
  v1::JobStatus response;
  stubs_->Run(options_, "CancelJob", [&](grpc::ClientContext& context) {
    return stubs_->training->CancelJob(&context, request, &response);
  });
  return proto::FromProto(response);
}

TrainingJob Client::WatchJob(const std::string& job_id,
                             const std::function<void(const TrainingJob&)>& update) {
  v1::JobRequest request;
  request.set_job_id(job_id);
  TrainingJob last;
  stubs_->Run(
      options_, "WatchJob",
      [&](grpc::ClientContext& context) {
        auto reader = stubs_->training->WatchJob(&context, request);
        v1::JobStatus status;
        while (reader->Read(&status)) {
          last = proto::FromProto(status);
          if (update) update(last);
        }
        return reader->Finish();
      },
      /*database=*/std::string(), /*with_deadline=*/false);
  return last;
}

std::vector<std::uint8_t> Client::DownloadVocabulary(const std::string& job_id,
                                                     VocabularyFormat format) {
  v1::DownloadRequest request;
  request.set_job_id(job_id);
  request.set_format(proto::ToProto(format));
  std::vector<std::uint8_t> file;
  stubs_->Run(options_, "DownloadVocabulary", [&](grpc::ClientContext& context) {
    file.clear();
    auto reader = stubs_->training->DownloadVocabulary(&context, request);
    v1::VocabularyChunk chunk;
    while (reader->Read(&chunk)) {
      if (chunk.offset() != file.size()) {
        context.TryCancel();
        reader->Finish();
        return grpc::Status(grpc::StatusCode::DATA_LOSS, "chunk out of order");
      }
      file.insert(file.end(), chunk.data().begin(), chunk.data().end());
    }
    grpc::Status status = reader->Finish();
    if (status.ok() && chunk.total_bytes() != file.size()) {
      return grpc::Status(grpc::StatusCode::DATA_LOSS, "download incomplete");
    }
    return status;
  });
  return file;
}

VocabularyInfo Client::ActivateVocabulary(const std::string& job_id) {
  v1::JobRequest request;
  request.set_job_id(job_id);
  v1::InfoResponse response;
  stubs_->Run(options_, "ActivateVocabulary", [&](grpc::ClientContext& context) {
    return stubs_->training->ActivateVocabulary(&context, request, &response);
  });
  return proto::FromProto(response);
}

// ---------------------------------------------------------------------------
// TransformSession.

// One TransformStream call as a callback reactor: Exchange() starts one read
// and one write and waits, with a time limit, for both; gRPC's threads only
// record what completed. A hold keeps the call from ending (OnDone) while
// this object may still start operations: the server may end the stream at
// any time, and an operation started after OnDone would touch a freed call.
// The hold goes once the stream is over for us (a failure, Close, the
// destructor); only then can OnDone come, which everything waits for.
class TransformSession::Stream final
    : public grpc::ClientBidiReactor<v1::TransformRequest, v1::TransformResponse> {
 public:
  Stream(Client::Stubs& stubs, const ClientOptions& options) {
    sent_expected_ = stubs.Prepare(options, context_, std::string(), /*with_expected=*/true);
    stubs.vocabulary->async()->TransformStream(&context_, this);
    AddHold();
    StartCall();
  }
  // Cancels the call if it is still ours and waits for its end: this object
  // must outlive OnDone.
  ~Stream() {
    if (held_) Release(/*cancel=*/true);
  }

  std::uint64_t sent_expected() const { return sent_expected_; }

  // Sends `request` and waits until `give_up` for its answer (`deadline`,
  // the option that set it, names it in the error). OK with the
  // answer in `response`; otherwise the status the stream ended with, this
  // stream is over and `request` is given back.
  grpc::Status Exchange(v1::TransformRequest* request, v1::TransformResponse* response,
                        std::chrono::steady_clock::time_point give_up,
                        std::chrono::milliseconds deadline) {
    if (!held_) return Ended();
    {
      std::lock_guard lock(mutex_);
      wrote_ = read_ = false;
    }
    request_.Swap(request);
    StartRead(&response_);
    StartWrite(&request_);
    bool answered = false;
    bool ok = false;
    {
      std::unique_lock lock(mutex_);
      answered = changed_.wait_until(lock, give_up, [&] { return wrote_ && read_; });
      ok = answered && write_ok_ && read_ok_;
    }
    if (ok) {
      response->Swap(&response_);
      return grpc::Status::OK;
    }
    // Unanswered in time: cancelled. A read or write that failed: the call
    // is ending, and its status says why.
    Release(/*cancel=*/!answered);
    request->Swap(&request_);  // The call is over: gRPC holds it no longer.
    if (!answered) {
      return grpc::Status(
          grpc::StatusCode::DEADLINE_EXCEEDED,
          "no answer within " + std::to_string(deadline.count()) + " ms (ClientOptions::deadline)");
    }
    return Ended();
  }

  // Half-closes the stream and waits up to `deadline` for its end (cancels it
  // past that). The status it ended with.
  grpc::Status Close(std::chrono::milliseconds deadline) {
    if (!held_) return FinalStatus();
    StartWritesDone();
    held_ = false;
    RemoveHold();
    if (AwaitDone(deadline)) return FinalStatus();
    context_.TryCancel();
    AwaitDone(std::chrono::milliseconds::max());
    return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "the stream did not end within " +
                                                                 std::to_string(deadline.count()) +
                                                                 " ms (ClientOptions::deadline)");
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard lock(mutex_);
    wrote_ = true;
    write_ok_ = ok;
    changed_.notify_all();
  }
  void OnReadDone(bool ok) override {
    std::lock_guard lock(mutex_);
    read_ = true;
    read_ok_ = ok;
    changed_.notify_all();
  }
  void OnDone(const grpc::Status& status) override {
    std::lock_guard lock(mutex_);
    done_ = true;
    status_ = status;
    changed_.notify_all();
  }

 private:
  // Gives up the hold (cancelling the call first when `cancel`) and waits
  // for OnDone.
  void Release(bool cancel) {
    if (cancel) context_.TryCancel();
    held_ = false;
    RemoveHold();
    AwaitDone(std::chrono::milliseconds::max());
  }

  // Waits up to `deadline` for OnDone; whether it came.
  bool AwaitDone(std::chrono::milliseconds deadline) {
    std::unique_lock lock(mutex_);
    if (deadline == std::chrono::milliseconds::max()) {
      changed_.wait(lock, [&] { return done_; });
      return true;
    }
    return changed_.wait_for(lock, deadline, [&] { return done_; });
  }

  // The status the call ended with (once OnDone has come).
  grpc::Status FinalStatus() const {
    std::lock_guard lock(mutex_);
    return status_;
  }

  // The status of a stream that is over before an answer; a server that
  // ended it with OK has not answered either.
  grpc::Status Ended() const {
    grpc::Status status = FinalStatus();
    if (!status.ok()) return status;
    return grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server ended the stream unanswered");
  }

  grpc::ClientContext context_;
  std::uint64_t sent_expected_ = 0;
  bool held_ = true;  // Touched by the owner's thread only.
  v1::TransformRequest request_;
  v1::TransformResponse response_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  bool wrote_ = false, write_ok_ = false;
  bool read_ = false, read_ok_ = false;
  bool done_ = false;
  grpc::Status status_;
};

TransformSession::TransformSession(Client& client) : client_(client) {}

TransformSession::~TransformSession() {
  try {
    Close();
  } catch (const Error&) {
    // Closing is best effort here; Close() reports it to a caller who asks.
  }
}

TransformResult TransformSession::Transform(const std::vector<std::uint8_t>& descriptors,
                                            bool with_features, int levelsup) {
  v1::TransformRequest request = TransformRequestOf(descriptors, with_features, levelsup);
  // A stream carries the expectation it opened with: one made before the
  // client's changed is closed first.
  if (stream_ && stream_->sent_expected() != client_.stubs_->ExpectedToSend()) {
    stream_->Close(client_.options_.deadline);
    stream_.reset();
  }
  // The channel's retry policy (max_attempts) repeats the opening of a
  // stream, as it repeats unary calls, but not a stream that has answered:
  // one that ends UNAVAILABLE after earlier answers (a server restarting,
  // a connection lost) is opened again once, within the deadline.
  const ClientOptions& options = client_.options_;
  const auto give_up = std::chrono::steady_clock::now() + options.deadline;
  bool answered_before = stream_ != nullptr;
  v1::TransformResponse response;
  for (;;) {
    if (!stream_) stream_ = std::make_unique<Stream>(*client_.stubs_, options);
    const grpc::Status status = stream_->Exchange(&request, &response, give_up, options.deadline);
    if (status.ok()) return proto::FromProto(response);
    const std::uint64_t sent_expected = stream_->sent_expected();
    stream_.reset();
    if (!answered_before || status.error_code() != grpc::StatusCode::UNAVAILABLE ||
        options.max_attempts < 2 || std::chrono::steady_clock::now() >= give_up) {
      Client::Stubs::Throw("TransformStream", status, sent_expected);
    }
    answered_before = false;
  }
}

TransformResult TransformSession::Transform(const cv::Mat& descriptors, bool with_features,
                                            int levelsup) {
  return Transform(DescriptorsFromMat(descriptors), with_features, levelsup);
}

void TransformSession::Close() {
  if (!stream_) return;
  const grpc::Status status = stream_->Close(client_.options_.deadline);
  const std::uint64_t sent_expected = stream_->sent_expected();
  stream_.reset();
  if (!status.ok()) Client::Stubs::Throw("TransformStream", status, sent_expected);
}

}  // namespace hbrb::client
