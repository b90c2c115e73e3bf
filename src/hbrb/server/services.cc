#include "hbrb/server/services.h"

#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <functional>
#include <mutex>
#include <optional>

#include "hbrb/core/scoring.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/database.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/loop_detectors.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::server {
namespace {

using Clock = std::chrono::steady_clock;

// Runs a handler body, turning every exception into a status: no library
// exception escapes a handler.
grpc::Status Guarded(const std::function<grpc::Status()>& body) {
  try {
    return body();
  } catch (const Error& e) {
    return proto::ToStatus(e);
  } catch (const std::bad_alloc&) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "server out of memory");
  } catch (const std::exception& e) {
    return grpc::Status(grpc::StatusCode::INTERNAL, std::string("internal error: ") + e.what());
  }
}

// Counts and (at debug level) logs one finished call.
class CallRecord {
 public:
  CallRecord(ServerStats* stats, const char* method, const grpc::ServerContextBase* context)
      : stats_(stats), method_(method), context_(context), start_(Clock::now()) {}
  void Done(const grpc::Status& status) {
    const auto micros =
        std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - start_).count();
    stats_->requests.fetch_add(1, std::memory_order_relaxed);
    stats_->busy_micros.fetch_add(static_cast<std::uint64_t>(micros), std::memory_order_relaxed);
    if (!status.ok()) stats_->errors.fetch_add(1, std::memory_order_relaxed);
    if (spdlog::should_log(spdlog::level::debug)) {
      spdlog::debug("{} {} -> {} ({} us){}{}", context_->peer(), method_,
                    static_cast<int>(status.error_code()), micros, status.ok() ? "" : ": ",
                    status.error_message());
    }
  }

 private:
  ServerStats* stats_;
  const char* method_;
  const grpc::ServerContextBase* context_;
  Clock::time_point start_;
};

// The common shape of every unary handler.
grpc::ServerUnaryReactor* Unary(const ServiceContext& env, grpc::CallbackServerContext* context,
                                const char* method, Role role,
                                const std::function<grpc::Status()>& body) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  CallRecord record(env.stats, method, context);
  grpc::Status status = env.authorizer->Check(*context, role);
  if (status.ok()) status = Guarded(body);
  record.Done(status);
  reactor->Finish(status);
  return reactor;
}

// A unary handler whose answer may come later: `body` gets the function that
// finishes the call and must call it exactly once, now or from another
// thread, unless it throws (the call then finishes with the error). Writes
// answer once their record is durable without holding a gRPC thread.
using Finisher = std::function<void(const grpc::Status&)>;
grpc::ServerUnaryReactor* DeferredUnary(const ServiceContext& env,
                                        grpc::CallbackServerContext* context, const char* method,
                                        Role role, const std::function<void(Finisher)>& body) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  auto record = std::make_shared<CallRecord>(env.stats, method, context);
  auto finish = [reactor, record](const grpc::Status& status) {
    record->Done(status);
    reactor->Finish(status);
  };
  grpc::Status status = env.authorizer->Check(*context, role);
  if (!status.ok()) {
    finish(status);
    return reactor;
  }
  bool started = false;
  status = Guarded([&] {
    body(finish);
    started = true;
    return grpc::Status::OK;
  });
  if (!started) finish(status);
  return reactor;
}

// The status of a deferred commit.
grpc::Status CommitStatus(std::exception_ptr failure) {
  if (!failure) return grpc::Status::OK;
  return Guarded([&]() -> grpc::Status { std::rethrow_exception(failure); });
}

bool DeadlinePassed(const grpc::CallbackServerContext* context) {
  return context->deadline() < std::chrono::system_clock::now() || context->IsCancelled();
}

void FillInfo(const ServedVocabulary& served, v1::InfoResponse* info) {
  const Vocabulary& vocabulary = *served.vocabulary;
  info->set_k(static_cast<std::uint32_t>(vocabulary.k()));
  info->set_l(static_cast<std::uint32_t>(vocabulary.L()));
  info->set_num_words(vocabulary.num_words());
  info->set_num_nodes(vocabulary.num_nodes());
  info->set_scoring(proto::ToProto(vocabulary.scoring()));
  info->set_weighting(proto::ToProto(vocabulary.weighting()));
  info->set_checksum(vocabulary.checksum());
  info->set_source_format(proto::ToProto(served.format));
  info->set_source(served.source);
  info->set_server_version(HBRB_VERSION);
  info->set_memory_bytes(vocabulary.memory_bytes());
  info->set_dead_words(served.stats.dead_words);
  for (std::size_t count : served.stats.nodes_at_depth) info->add_nodes_at_depth(count);
}

void TransformOne(const Vocabulary& vocabulary, const v1::TransformRequest& request,
                  const std::string& field, v1::TransformResponse* response) {
  const std::size_t n = proto::DescriptorCount(request.descriptors(), field);
  BowVector bow;
  FeatureVector features;
  vocabulary.Transform(proto::DescriptorData(request.descriptors()), n, &bow,
                       request.with_features() ? &features : nullptr,
                       static_cast<int>(request.levelsup()));
  proto::ToProto(bow, response->mutable_bow());
  if (request.with_features()) proto::ToProto(features, response->mutable_features());
  response->set_vocabulary_checksum(vocabulary.checksum());
  response->set_frame_id(request.frame_id());
  response->set_num_descriptors(static_cast<std::uint32_t>(n));
}

// Word ids of a client vector must exist in the vocabulary.
void CheckWords(const BowVector& bow, const Vocabulary& vocabulary, const std::string& field) {
  if (!bow.empty() && bow.back().word >= vocabulary.num_words()) {
    throw Error(ErrorCode::kInvalidArgument, field + ": word id " +
                                                 std::to_string(bow.back().word) +
                                                 " is not below the vocabulary's " +
                                                 std::to_string(vocabulary.num_words()) + " words");
  }
}

BowVector OperandVector(const v1::ScoreOperand& operand, const Vocabulary& vocabulary,
                        const std::string& field) {
  switch (operand.value_case()) {
    case v1::ScoreOperand::kBow: {
      BowVector bow = proto::FromProto(operand.bow(), field + ".bow");
      CheckWords(bow, vocabulary, field + ".bow");
      return bow;
    }
    case v1::ScoreOperand::kDescriptors: {
      const std::size_t n = proto::DescriptorCount(operand.descriptors(), field + ".descriptors");
      BowVector bow;
      vocabulary.Transform(proto::DescriptorData(operand.descriptors()), n, &bow);
      return bow;
    }
    default:
      throw Error(ErrorCode::kInvalidArgument, field + ": give a bow vector or descriptors");
  }
}

// ---------------------------------------------------------------------------

// A keyframe stream: read one request, write its response, repeat.
class TransformStreamReactor
    : public grpc::ServerBidiReactor<v1::TransformRequest, v1::TransformResponse> {
 public:
  TransformStreamReactor(const ServiceContext& env, grpc::CallbackServerContext* context)
      : env_(env), record_(env.stats, "TransformStream", context) {
    grpc::Status status = env_.authorizer->Check(*context, Role::kRead);
    if (!status.ok()) {
      Finish(status);
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      Finish(grpc::Status::OK);
      return;
    }
    response_.Clear();
    grpc::Status status = Guarded([&] {
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      TransformOne(*served->vocabulary, request_, "descriptors", &response_);
      return grpc::Status::OK;
    });
    if (!status.ok()) {
      Finish(status);
      return;
    }
    StartWrite(&response_);
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      Finish(grpc::Status(grpc::StatusCode::CANCELLED, "stream closed by the client"));
      return;
    }
    StartRead(&request_);
  }

  void OnDone() override {
    record_.Done(grpc::Status::OK);
    delete this;
  }

 private:
  const ServiceContext& env_;
  CallRecord record_;
  v1::TransformRequest request_;
  v1::TransformResponse response_;
};

class VocabularyServiceImpl final : public v1::VocabularyService::CallbackService {
 public:
  explicit VocabularyServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerUnaryReactor* Info(grpc::CallbackServerContext* context, const v1::InfoRequest*,
                                 v1::InfoResponse* response) override {
    return Unary(env_, context, "Info", Role::kRead, [&] {
      FillInfo(*env_.vocabulary->Get(), response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* Transform(grpc::CallbackServerContext* context,
                                      const v1::TransformRequest* request,
                                      v1::TransformResponse* response) override {
    return Unary(env_, context, "Transform", Role::kRead, [&] {
      TransformOne(*env_.vocabulary->Get()->vocabulary, *request, "descriptors", response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* TransformBatch(grpc::CallbackServerContext* context,
                                           const v1::TransformBatchRequest* request,
                                           v1::TransformBatchResponse* response) override {
    return Unary(env_, context, "TransformBatch", Role::kRead, [&] {
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      response->mutable_results()->Reserve(request->images_size());
      for (int i = 0; i < request->images_size(); ++i) {
        if (DeadlinePassed(context)) {
          return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                              "deadline passed after " + std::to_string(i) + " images");
        }
        TransformOne(*served->vocabulary, request->images(i),
                     "images[" + std::to_string(i) + "].descriptors", response->add_results());
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerBidiReactor<v1::TransformRequest, v1::TransformResponse>* TransformStream(
      grpc::CallbackServerContext* context) override {
    return new TransformStreamReactor(env_, context);
  }

  grpc::ServerUnaryReactor* Score(grpc::CallbackServerContext* context,
                                  const v1::ScoreRequest* request,
                                  v1::ScoreResponse* response) override {
    return Unary(env_, context, "Score", Role::kRead, [&] {
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      const Vocabulary& vocabulary = *served->vocabulary;
      BowVector a = OperandVector(request->a(), vocabulary, "a");
      BowVector b = OperandVector(request->b(), vocabulary, "b");
      const std::optional<ScoringType> requested = proto::FromProto(request->scoring());
      const ScoringType scoring = requested.value_or(vocabulary.scoring());
      if (scoring != vocabulary.scoring()) {
        NormalizeForScoring(&a, scoring);
        NormalizeForScoring(&b, scoring);
      }
      response->set_score(hbrb::Score(a, b, scoring));
      response->set_scoring(proto::ToProto(scoring));
      return grpc::Status::OK;
    });
  }

 private:
  const ServiceContext& env_;
};

// ---------------------------------------------------------------------------

void FillDatabaseInfo(const std::string& name, const Database& database,
                      std::uint32_t served_checksum, v1::DatabaseInfo* info) {
  info->set_name(name);
  info->set_entries(database.size());
  info->set_vocabulary_checksum(database.vocabulary_checksum());
  info->set_next_entry_id(database.next_id());
  info->set_usable(database.vocabulary_checksum() == served_checksum);
}

// A database and the served vocabulary, checked to belong together.
struct UsableDatabase {
  std::shared_ptr<Database> database;
  ServedVocabularyPtr served;
};

UsableDatabase OpenUsable(const ServiceContext& env, const std::string& name) {
  UsableDatabase result{env.databases->Get(name), env.vocabulary->Get()};
  const std::uint32_t served = result.served->vocabulary->checksum();
  if (result.database->vocabulary_checksum() != served) {
    char message[256];
    std::snprintf(message, sizeof(message),
                  "database '%s' belongs to vocabulary %08x but %08x is served; serve that "
                  "vocabulary again or drop and recreate the database",
                  name.c_str(), result.database->vocabulary_checksum(), served);
    throw Error(ErrorCode::kFailedPrecondition, message);
  }
  return result;
}

template <typename Request>
BowVector RequestVector(const Request& request, const Vocabulary& vocabulary) {
  if (request.has_bow()) {
    BowVector bow = proto::FromProto(request.bow(), "bow");
    CheckWords(bow, vocabulary, "bow");
    return bow;
  }
  const std::size_t n = proto::DescriptorCount(request.descriptors(), "descriptors");
  BowVector bow;
  vocabulary.Transform(proto::DescriptorData(request.descriptors()), n, &bow);
  return bow;
}

class DatabaseServiceImpl final : public v1::PlaceDatabaseService::CallbackService {
 public:
  explicit DatabaseServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerUnaryReactor* CreateDatabase(grpc::CallbackServerContext* context,
                                           const v1::CreateDatabaseRequest* request,
                                           v1::DatabaseInfo* response) override {
    return Unary(env_, context, "CreateDatabase", Role::kWrite, [&] {
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      auto database = env_.databases->Create(request->name(), served->vocabulary->checksum(),
                                             served->vocabulary->scoring());
      FillDatabaseInfo(request->name(), *database, served->vocabulary->checksum(), response);
      spdlog::info("database '{}' created", request->name());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* DropDatabase(grpc::CallbackServerContext* context,
                                         const v1::DropDatabaseRequest* request,
                                         v1::DropDatabaseResponse*) override {
    return Unary(env_, context, "DropDatabase", Role::kAdmin, [&] {
      env_.databases->Drop(request->name());
      loop_detectors_.Forget(request->name());
      spdlog::info("database '{}' dropped", request->name());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ListDatabases(grpc::CallbackServerContext* context,
                                          const v1::ListDatabasesRequest*,
                                          v1::ListDatabasesResponse* response) override {
    return Unary(env_, context, "ListDatabases", Role::kRead, [&] {
      const std::uint32_t served = env_.vocabulary->Get()->vocabulary->checksum();
      for (const auto& [name, database] : env_.databases->List()) {
        FillDatabaseInfo(name, *database, served, response->add_databases());
      }
      for (const auto& [name, error] : env_.databases->Unavailable()) {
        v1::UnavailableDatabase* unavailable = response->add_unavailable();
        unavailable->set_name(name);
        unavailable->set_error(error);
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* GetDatabase(grpc::CallbackServerContext* context,
                                        const v1::GetDatabaseRequest* request,
                                        v1::DatabaseInfo* response) override {
    return Unary(env_, context, "GetDatabase", Role::kRead, [&] {
      const std::uint32_t served = env_.vocabulary->Get()->vocabulary->checksum();
      FillDatabaseInfo(request->name(), *env_.databases->Get(request->name()), served, response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* AddEntry(grpc::CallbackServerContext* context,
                                     const v1::AddEntryRequest* request,
                                     v1::AddEntryResponse* response) override {
    return DeferredUnary(env_, context, "AddEntry", Role::kWrite, [&](Finisher finish) {
      UsableDatabase target = OpenUsable(env_, request->database());
      BowVector bow = RequestVector(*request, *target.served->vocabulary);
      EntryMetadata metadata{request->timestamp(), request->metadata()};
      // The callback must not own the database: it may run on the log's thread.
      target.database->AddDeferred(std::move(bow), std::move(metadata), {},
                                   [response, finish](EntryId id, std::exception_ptr failure) {
                                     if (!failure) response->set_entry_id(id);
                                     finish(CommitStatus(failure));
                                   });
    });
  }

  grpc::ServerUnaryReactor* EraseEntry(grpc::CallbackServerContext* context,
                                       const v1::EraseEntryRequest* request,
                                       v1::EraseEntryResponse*) override {
    return DeferredUnary(env_, context, "EraseEntry", Role::kWrite, [&](Finisher finish) {
      env_.databases->Get(request->database())
          ->EraseDeferred(request->entry_id(), [finish](EntryId, std::exception_ptr failure) {
            finish(CommitStatus(failure));
          });
    });
  }

  grpc::ServerUnaryReactor* Query(grpc::CallbackServerContext* context,
                                  const v1::QueryRequest* request,
                                  v1::QueryResponse* response) override {
    return Unary(env_, context, "Query", Role::kRead, [&] {
      UsableDatabase target = OpenUsable(env_, request->database());
      const BowVector bow = RequestVector(*request, *target.served->vocabulary);
      DatabaseQueryOptions options;
      options.max_results = request->max_results() == 0 ? 10 : request->max_results();
      if (request->max_id() > 0) options.max_id = request->max_id();
      options.min_score = request->min_score();
      for (const DatabaseQueryResult& hit : target.database->Query(bow, options)) {
        v1::QueryResult* result = response->add_results();
        result->set_entry_id(hit.entry);
        result->set_score(hit.score);
        result->set_timestamp(hit.metadata.timestamp);
        if (request->with_metadata()) result->set_metadata(hit.metadata.data);
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* DetectLoop(grpc::CallbackServerContext* context,
                                       const v1::DetectLoopRequest* request,
                                       v1::DetectLoopResponse* response) override {
    const Role role = request->query_only() ? Role::kRead : Role::kWrite;
    return DeferredUnary(env_, context, "DetectLoop", role, [&](Finisher finish) {
      UsableDatabase target = OpenUsable(env_, request->database());
      if (target.served->vocabulary->scoring() == ScoringType::kKL) {
        throw Error(ErrorCode::kFailedPrecondition,
                    "the served vocabulary scores by KL, a divergence; loop detection needs a "
                    "similarity scoring");
      }
      const Frame frame = proto::FromProto(request->frame(), "frame");
      const std::shared_ptr<LoopDetector> detector =
          loop_detectors_.Get(request->database(), target.database, target.served->vocabulary,
                              proto::FromProto(request->options()));
      // An added frame is answered once durable, without holding this thread.
      detector->DetectDeferred(
          frame, !request->query_only(),
          [response, finish](const LoopResult& result, std::exception_ptr failure) {
            if (!failure) proto::ToProto(result, response);
            finish(CommitStatus(failure));
          });
    });
  }

 private:
  const ServiceContext& env_;
  LoopDetectors loop_detectors_;
};

// ---------------------------------------------------------------------------

grpc::Status ValidateTrainOptions(const v1::TrainOptions& options) {
  if (options.k() < 2) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "options.k: " + std::to_string(options.k()) + " (must be at least 2)");
  }
  if (options.k() > 255) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "options.k: " + std::to_string(options.k()) + " (must be at most 255)");
  }
  if (options.l() < 1 || options.l() > 10) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "options.L: " + std::to_string(options.l()) + " (must be 1 to 10)");
  }
  if (!v1::Clusterer_IsValid(options.clusterer())) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "options.clusterer: unknown value");
  }
  proto::FromProto(options.scoring());
  proto::FromProto(options.weighting());
  return grpc::Status::OK;
}

// Receives a training upload. The job is created only when the client has
// closed its side cleanly; a broken or cancelled stream leaves nothing.
class UploadReactor : public grpc::ServerReadReactor<v1::UploadTrainingRequest> {
 public:
  UploadReactor(const ServiceContext& env, grpc::CallbackServerContext* context,
                v1::UploadTrainingResponse* response)
      : env_(env),
        context_(context),
        response_(response),
        record_(env.stats, "UploadTraining", context) {
    grpc::Status status = env_.authorizer->Check(*context, Role::kTrain);
    if (status.ok() && !env_.jobs->has_trainer()) {
      status = grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "this server has no trainer");
    }
    if (status.ok())
      status = Guarded([&] {
        env_.jobs->CheckQueueSpace();
        return grpc::Status::OK;
      });
    if (!status.ok()) {
      End(status);
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      if (context_->IsCancelled()) {
        End(grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled by the client"));
        return;
      }
      End(Guarded([&] { return Complete(); }));
      return;
    }
    grpc::Status status = Guarded([&] { return Accept(); });
    if (!status.ok()) {
      End(status);
      return;
    }
    StartRead(&request_);
  }

  void OnDone() override {
    // The client never learnt of the job (it went away): it must not exist.
    if (!job_id_.empty() && context_->IsCancelled()) {
      spdlog::info("training upload {} was not acknowledged; discarding it", job_id_);
      env_.jobs->Discard(job_id_);
    }
    env_.jobs->Release(reserved_);
    delete this;
  }

 private:
  grpc::Status Accept() {
    if (messages_++ == 0) {
      if (!request_.has_options()) {
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                            "the first upload message must carry options");
      }
      grpc::Status status = ValidateTrainOptions(request_.options());
      if (!status.ok()) return status;
      options_ = request_.options();
    } else if (request_.has_options()) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "options are allowed in the first upload message only");
    }
    std::size_t bytes = 0;
    for (int i = 0; i < request_.images_size(); ++i) {
      proto::DescriptorCount(request_.images(i),
                             "images[" + std::to_string(data_.num_images() + i) + "]");
      bytes += request_.images(i).size();
    }
    if (data_.descriptors.size() + bytes > env_.max_upload_bytes) {
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          "upload exceeds the server's limit of " +
                              std::to_string(env_.max_upload_bytes >> 20) + " MiB");
    }
    env_.jobs->Reserve(bytes);
    reserved_ += bytes;
    for (const std::string& image : request_.images()) {
      data_.AddImage(proto::DescriptorData(image), image.size() / kDescriptorBytes);
    }
    return grpc::Status::OK;
  }

  grpc::Status Complete() {
    if (messages_ == 0) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "empty upload: no options");
    }
    if (data_.descriptors.empty()) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "upload holds no descriptors to train on");
    }
    const std::size_t images = data_.num_images();
    const std::size_t descriptors = data_.descriptors.size() / kDescriptorBytes;
    job_id_ = env_.jobs->Submit(std::move(data_), options_);
    reserved_ = 0;  // Now owned by the job.
    response_->set_job_id(job_id_);
    response_->set_images(images);
    response_->set_descriptors(descriptors);
    spdlog::info("training {} queued: {} images, {} descriptors, k={} L={}", job_id_, images,
                 descriptors, options_.k(), options_.l());
    return grpc::Status::OK;
  }

  void End(const grpc::Status& status) {
    record_.Done(status);
    Finish(status);
  }

  const ServiceContext& env_;
  grpc::CallbackServerContext* context_;
  v1::UploadTrainingResponse* response_;
  CallRecord record_;
  v1::UploadTrainingRequest request_;
  v1::TrainOptions options_;
  TrainingSet data_;
  std::size_t reserved_ = 0;
  std::size_t messages_ = 0;
  std::string job_id_;
};

// Streams a job's status whenever it changes, coalescing bursts, until the
// job ends or the client goes away.
class WatchReactor : public grpc::ServerWriteReactor<v1::JobStatus> {
 public:
  WatchReactor(const ServiceContext& env, grpc::CallbackServerContext* context,
               const std::string& job_id)
      : env_(env), record_(env.stats, "WatchJob", context) {
    grpc::Status status = env_.authorizer->Check(*context, Role::kTrain);
    if (status.ok()) {
      status = Guarded([&] {
        subscription_ =
            env_.jobs->Subscribe(job_id, [this](const v1::JobStatus& update) { OnUpdate(update); });
        return grpc::Status::OK;
      });
    }
    if (!status.ok()) {
      std::lock_guard lock(mutex_);
      FinishLocked(status);
    }
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard lock(mutex_);
    writing_ = false;
    if (!ok) {
      FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "watcher went away"));
      return;
    }
    if (JobManager::IsFinal(sent_.state())) {
      FinishLocked(grpc::Status::OK);
      return;
    }
    WriteNextLocked();
  }

  void OnCancel() override {
    std::lock_guard lock(mutex_);
    FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "watch cancelled"));
  }

  void OnDone() override {
    if (subscription_ != 0) env_.jobs->Unsubscribe(subscription_);
    delete this;
  }

 private:
  void OnUpdate(const v1::JobStatus& update) {
    std::lock_guard lock(mutex_);
    pending_ = update;
    if (!writing_ && !finished_) WriteNextLocked();
  }

  void WriteNextLocked() {
    if (!pending_.has_value() || finished_) return;
    sent_ = std::move(*pending_);
    pending_.reset();
    writing_ = true;
    StartWrite(&sent_);
  }

  void FinishLocked(const grpc::Status& status) {
    if (finished_) return;
    finished_ = true;
    record_.Done(status);
    Finish(status);
  }

  const ServiceContext& env_;
  CallRecord record_;
  std::mutex mutex_;
  std::uint64_t subscription_ = 0;
  std::optional<v1::JobStatus> pending_;
  v1::JobStatus sent_;
  bool writing_ = false;
  bool finished_ = false;
};

class DownloadReactor : public grpc::ServerWriteReactor<v1::VocabularyChunk> {
 public:
  DownloadReactor(const ServiceContext& env, grpc::CallbackServerContext* context,
                  const v1::DownloadRequest& request)
      : record_(env.stats, "DownloadVocabulary", context) {
    grpc::Status status = env.authorizer->Check(*context, Role::kTrain);
    if (status.ok()) {
      status = Guarded([&] {
        VocabularyPtr vocabulary = request.job_id().empty() ? env.vocabulary->Get()->vocabulary
                                                            : env.jobs->Result(request.job_id());
        const VocabularyFormat format =
            proto::FromProto(request.format()).value_or(VocabularyFormat::kNative);
        if (format != VocabularyFormat::kNative && format != VocabularyFormat::kOrbSlamText &&
            format != VocabularyFormat::kOrbSlamBinary) {
          return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                              "format: downloads are native, orbslam-txt or orbslam-bin");
        }
        file_ = SerializeVocabulary(*vocabulary, format);
        checksum_ = vocabulary->checksum();
        chunk_bytes_ = request.chunk_bytes() == 0 ? (1u << 20) : request.chunk_bytes();
        chunk_bytes_ = std::min<std::size_t>(chunk_bytes_, 4u << 20);
        return grpc::Status::OK;
      });
    }
    if (!status.ok()) {
      End(status);
      return;
    }
    WriteNext();
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      End(grpc::Status(grpc::StatusCode::CANCELLED, "download abandoned by the client"));
      return;
    }
    if (offset_ >= file_.size()) {
      End(grpc::Status::OK);
      return;
    }
    WriteNext();
  }

  void OnDone() override { delete this; }

 private:
  void WriteNext() {
    const std::size_t size = std::min(chunk_bytes_, file_.size() - offset_);
    chunk_.set_offset(offset_);
    chunk_.set_data(file_.data() + offset_, size);
    chunk_.set_total_bytes(file_.size());
    chunk_.set_vocabulary_checksum(checksum_);
    offset_ += size;
    if (offset_ >= file_.size() && size == 0) {
      End(grpc::Status::OK);
      return;
    }
    StartWrite(&chunk_);
  }

  void End(const grpc::Status& status) {
    record_.Done(status);
    Finish(status);
  }

  CallRecord record_;
  std::vector<std::uint8_t> file_;
  std::uint32_t checksum_ = 0;
  std::size_t chunk_bytes_ = 1u << 20;
  std::size_t offset_ = 0;
  v1::VocabularyChunk chunk_;
};

class TrainingServiceImpl final : public v1::TrainingService::CallbackService {
 public:
  explicit TrainingServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerReadReactor<v1::UploadTrainingRequest>* UploadTraining(
      grpc::CallbackServerContext* context, v1::UploadTrainingResponse* response) override {
    return new UploadReactor(env_, context, response);
  }

  grpc::ServerUnaryReactor* GetJob(grpc::CallbackServerContext* context,
                                   const v1::JobRequest* request,
                                   v1::JobStatus* response) override {
    return Unary(env_, context, "GetJob", Role::kTrain, [&] {
      *response = env_.jobs->Status(request->job_id());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ListJobs(grpc::CallbackServerContext* context,
                                     const v1::ListJobsRequest*,
                                     v1::ListJobsResponse* response) override {
    return Unary(env_, context, "ListJobs", Role::kTrain, [&] {
      for (v1::JobStatus& status : env_.jobs->List()) *response->add_jobs() = std::move(status);
      return grpc::Status::OK;
    });
  }

  grpc::ServerWriteReactor<v1::JobStatus>* WatchJob(grpc::CallbackServerContext* context,
                                                    const v1::JobRequest* request) override {
    return new WatchReactor(env_, context, request->job_id());
  }

  grpc::ServerUnaryReactor* CancelJob(grpc::CallbackServerContext* context,
                                      const v1::JobRequest* request,
                                      v1::JobStatus* response) override {
    return Unary(env_, context, "CancelJob", Role::kTrain, [&] {
      *response = env_.jobs->Cancel(request->job_id());
      spdlog::info("training {} cancel requested", request->job_id());
      return grpc::Status::OK;
    });
  }

  grpc::ServerWriteReactor<v1::VocabularyChunk>* DownloadVocabulary(
      grpc::CallbackServerContext* context, const v1::DownloadRequest* request) override {
    return new DownloadReactor(env_, context, *request);
  }

  grpc::ServerUnaryReactor* ActivateVocabulary(grpc::CallbackServerContext* context,
                                               const v1::JobRequest* request,
                                               v1::InfoResponse* response) override {
    return Unary(env_, context, "ActivateVocabulary", Role::kAdmin, [&] {
      VocabularyPtr vocabulary = env_.jobs->Result(request->job_id());
      ServedVocabularyPtr next =
          MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "job:" + request->job_id());
      ServedVocabularyPtr previous = env_.vocabulary->Swap(next);
      env_.jobs->SetActive(request->job_id());
      spdlog::info("now serving vocabulary {:08x} from {} (was {:08x})", vocabulary->checksum(),
                   request->job_id(), previous->vocabulary->checksum());
      FillInfo(*next, response);
      return grpc::Status::OK;
    });
  }

 private:
  const ServiceContext& env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeVocabularyService(const ServiceContext& context) {
  return std::make_unique<VocabularyServiceImpl>(context);
}
std::unique_ptr<grpc::Service> MakeDatabaseService(const ServiceContext& context) {
  return std::make_unique<DatabaseServiceImpl>(context);
}
std::unique_ptr<grpc::Service> MakeTrainingService(const ServiceContext& context) {
  return std::make_unique<TrainingServiceImpl>(context);
}

}  // namespace hbrb::server
