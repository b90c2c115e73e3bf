#include "hbrb/client/client.h"

#include <grpcpp/grpcpp.h>

#include <opencv2/core/mat.hpp>
#include <thread>

#include "grpc/health/v1/health.grpc.pb.h"
#include "hbrb/features/opencv.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::client {
namespace {

std::string StatusName(grpc::StatusCode code) {
  static const char* const kNames[] = {"OK",
                                       "CANCELLED",
                                       "UNKNOWN",
                                       "INVALID_ARGUMENT",
                                       "DEADLINE_EXCEEDED",
                                       "NOT_FOUND",
                                       "ALREADY_EXISTS",
                                       "PERMISSION_DENIED",
                                       "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION",
                                       "ABORTED",
                                       "OUT_OF_RANGE",
                                       "UNIMPLEMENTED",
                                       "INTERNAL",
                                       "UNAVAILABLE",
                                       "DATA_LOSS",
                                       "UNAUTHENTICATED"};
  const int index = static_cast<int>(code);
  return index >= 0 && index < 17 ? kNames[index] : std::to_string(index);
}

std::string ReadText(const std::string& path) {
  const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace

RpcError::RpcError(const std::string& method, const grpc::Status& status)
    : Error(proto::ErrorCodeFromStatus(status.error_code()),
            method + ": " + status.error_message() + " [" + StatusName(status.error_code()) + "]"),
      status_code_(status.error_code()) {}

std::vector<std::uint8_t> DescriptorsFromMat(const cv::Mat& descriptors) {
  return PackDescriptors(descriptors);
}

struct Client::Stubs {
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::VocabularyService::Stub> vocabulary;
  std::unique_ptr<v1::PlaceDatabaseService::Stub> databases;
  std::unique_ptr<v1::TrainingService::Stub> training;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;

  // Runs one call, retrying idempotent ones while the server is unavailable.
  template <typename Call>
  void Run(const ClientOptions& options, const char* method, bool idempotent, Call&& call,
           bool with_deadline = true) {
    std::chrono::milliseconds delay = options.retry_backoff;
    for (int attempt = 1;; ++attempt) {
      grpc::ClientContext context;
      if (with_deadline) context.set_deadline(std::chrono::system_clock::now() + options.deadline);
      if (!options.token.empty()) context.AddMetadata("authorization", "Bearer " + options.token);
      const grpc::Status status = call(context);
      if (status.ok()) return;
      if (!idempotent || status.error_code() != grpc::StatusCode::UNAVAILABLE ||
          attempt >= options.max_attempts) {
        throw RpcError(method, status);
      }
      std::this_thread::sleep_for(delay);
      delay *= 2;
    }
  }
};

Client::Client(ClientOptions options) : options_(std::move(options)), stubs_(new Stubs) {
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
  grpc::ChannelArguments arguments;
  arguments.SetMaxReceiveMessageSize(static_cast<int>(options_.max_message_bytes));
  arguments.SetMaxSendMessageSize(static_cast<int>(options_.max_message_bytes));
  if (!options_.tls_server_name.empty()) {
    arguments.SetSslTargetNameOverride(options_.tls_server_name);
  }
  stubs_->channel = grpc::CreateCustomChannel(options_.server, credentials, arguments);
  stubs_->vocabulary = v1::VocabularyService::NewStub(stubs_->channel);
  stubs_->databases = v1::PlaceDatabaseService::NewStub(stubs_->channel);
  stubs_->training = v1::TrainingService::NewStub(stubs_->channel);
  stubs_->health = grpc::health::v1::Health::NewStub(stubs_->channel);
}

Client::~Client() = default;

std::shared_ptr<grpc::Channel> Client::channel() const { return stubs_->channel; }

void Client::Call(const char* method, bool idempotent,
                  const std::function<grpc::Status(grpc::ClientContext&)>& call) {
  stubs_->Run(options_, method, idempotent, call);
}

void ClientOptions::Check() const {
  const auto fail = [](const std::string& message) {
    throw Error(ErrorCode::kInvalidArgument, "client options: " + message);
  };
  if (server.empty()) fail("server: empty (give host:port)");
  if (deadline.count() < 1) fail("deadline: below 1 ms");
  if (max_attempts < 1) fail("max_attempts: below 1");
  if (retry_backoff.count() < 0) fail("retry_backoff: negative");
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
  stubs_->Run(options_, "Health.Check", true, [&](grpc::ClientContext& context) {
    return stubs_->health->Check(&context, request, &response);
  });
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

VocabularyInfo Client::Info() {
  v1::InfoRequest request;
  v1::InfoResponse response;
  stubs_->Run(options_, "Info", true, [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->Info(&context, request, &response);
  });
  return proto::FromProto(response);
}

TransformResult Client::Transform(const std::uint8_t* descriptors, std::size_t n,
                                  bool with_features, int levelsup) {
  return Transform(std::vector<std::uint8_t>(descriptors, descriptors + n * kDescriptorBytes),
                   with_features, levelsup);
}

TransformResult Client::Transform(const std::vector<std::uint8_t>& descriptors, bool with_features,
                                  int levelsup) {
  v1::TransformRequest request;
  request.set_descriptors(descriptors.data(), descriptors.size());
  request.set_with_features(with_features);
  request.set_levelsup(static_cast<std::uint32_t>(levelsup));
  v1::TransformResponse response;
  stubs_->Run(options_, "Transform", true, [&](grpc::ClientContext& context) {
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
  stubs_->Run(options_, "TransformBatch", true, [&](grpc::ClientContext& context) {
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
  stubs_->Run(options_, "Score", true, [&](grpc::ClientContext& context) {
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
  stubs_->Run(options_, "Score", true, [&](grpc::ClientContext& context) {
    return stubs_->vocabulary->Score(&context, request, &response);
  });
  return response.score();
}

DatabaseInfo Client::CreateDatabase(const std::string& name) {
  v1::CreateDatabaseRequest request;
  request.set_name(name);
  v1::DatabaseInfo response;
  stubs_->Run(options_, "CreateDatabase", false, [&](grpc::ClientContext& context) {
    return stubs_->databases->CreateDatabase(&context, request, &response);
  });
  return proto::FromProto(response);
}

void Client::DropDatabase(const std::string& name) {
  v1::DropDatabaseRequest request;
  request.set_name(name);
  v1::DropDatabaseResponse response;
  stubs_->Run(options_, "DropDatabase", false, [&](grpc::ClientContext& context) {
    return stubs_->databases->DropDatabase(&context, request, &response);
  });
}

std::vector<DatabaseInfo> Client::ListDatabases(std::vector<UnavailableDatabase>* unavailable) {
  v1::ListDatabasesRequest request;
  v1::ListDatabasesResponse response;
  stubs_->Run(options_, "ListDatabases", true, [&](grpc::ClientContext& context) {
    return stubs_->databases->ListDatabases(&context, request, &response);
  });
  if (unavailable != nullptr) {
    unavailable->clear();
    for (const auto& database : response.unavailable()) {
      unavailable->push_back(proto::FromProto(database));
    }
  }
  std::vector<DatabaseInfo> databases;
  for (const auto& database : response.databases()) databases.push_back(proto::FromProto(database));
  return databases;
}

DatabaseInfo Client::GetDatabase(const std::string& name) {
  v1::GetDatabaseRequest request;
  request.set_name(name);
  v1::DatabaseInfo response;
  stubs_->Run(options_, "GetDatabase", true, [&](grpc::ClientContext& context) {
    return stubs_->databases->GetDatabase(&context, request, &response);
  });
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
  stubs_->Run(options_, "AddEntry", false, [&](grpc::ClientContext& context) {
    return stubs_->databases->AddEntry(&context, request, &response);
  });
  return response.entry_id();
}

EntryId Client::AddEntry(const std::string& database, const BowVector& bow,
                         const EntryMetadata& metadata) {
  v1::AddEntryRequest request;
  request.set_database(database);
  proto::ToProto(bow, request.mutable_bow());
  SetMetadata(metadata, &request);
  v1::AddEntryResponse response;
  stubs_->Run(options_, "AddEntry", false, [&](grpc::ClientContext& context) {
    return stubs_->databases->AddEntry(&context, request, &response);
  });
  return response.entry_id();
}

void Client::EraseEntry(const std::string& database, EntryId entry) {
  v1::EraseEntryRequest request;
  request.set_database(database);
  request.set_entry_id(entry);
  v1::EraseEntryResponse response;
  stubs_->Run(options_, "EraseEntry", false, [&](grpc::ClientContext& context) {
    return stubs_->databases->EraseEntry(&context, request, &response);
  });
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
  stubs_->Run(options_, "Query", true, [&](grpc::ClientContext& context) {
    return stubs_->databases->Query(&context, request, &response);
  });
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
  stubs_->Run(options_, "Query", true, [&](grpc::ClientContext& context) {
    return stubs_->databases->Query(&context, request, &response);
  });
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
  stubs_->Run(options_, "DetectLoop", /*idempotent=*/!add, [&](grpc::ClientContext& context) {
    return stubs_->databases->DetectLoop(&context, request, &response);
  });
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
      options_, "UploadTraining", false,
      [&](grpc::ClientContext& context) {
        auto writer = stubs_->training->UploadTraining(&context, &response);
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
      /*with_deadline=*/false);
  return response.job_id();
}

TrainingJob Client::GetJob(const std::string& job_id) {
  v1::JobRequest request;
  request.set_job_id(job_id);
  v1::JobStatus response;
  stubs_->Run(options_, "GetJob", true, [&](grpc::ClientContext& context) {
    return stubs_->training->GetJob(&context, request, &response);
  });
  return proto::FromProto(response);
}

std::vector<TrainingJob> Client::ListJobs() {
  v1::ListJobsRequest request;
  v1::ListJobsResponse response;
  stubs_->Run(options_, "ListJobs", true, [&](grpc::ClientContext& context) {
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
  stubs_->Run(options_, "CancelJob", true, [&](grpc::ClientContext& context) {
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
      options_, "WatchJob", true,
      [&](grpc::ClientContext& context) {
        auto reader = stubs_->training->WatchJob(&context, request);
        v1::JobStatus status;
        while (reader->Read(&status)) {
          last = proto::FromProto(status);
          if (update) update(last);
        }
        return reader->Finish();
      },
      /*with_deadline=*/false);
  return last;
}

std::vector<std::uint8_t> Client::DownloadVocabulary(const std::string& job_id,
                                                     VocabularyFormat format) {
  v1::DownloadRequest request;
  request.set_job_id(job_id);
  request.set_format(proto::ToProto(format));
  std::vector<std::uint8_t> file;
  stubs_->Run(options_, "DownloadVocabulary", true, [&](grpc::ClientContext& context) {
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
  stubs_->Run(options_, "ActivateVocabulary", true, [&](grpc::ClientContext& context) {
    return stubs_->training->ActivateVocabulary(&context, request, &response);
  });
  return proto::FromProto(response);
}

}  // namespace hbrb::client
