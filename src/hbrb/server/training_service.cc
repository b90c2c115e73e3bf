// hbrb.v1.TrainingService: training uploads, jobs, downloads and activation.
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/active_vocabulary.h"
#include "hbrb/server/call_helpers.h"
#include "hbrb/server/services.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::server {
namespace {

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
      status = grpc::Status(grpc::StatusCode::UNIMPLEMENTED,
                            "this server does not train (started with --no-training): send "
                            "training to a replica that does");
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
      options_ = proto::FromProto(request_.options());  // Validates.
      if (options_.threads > env_.max_train_threads) {
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                            "options.threads: " + std::to_string(options_.threads) +
                                " is above the server's cap of " +
                                std::to_string(env_.max_train_threads) +
                                " training threads (0 = the server's default)");
      }
    } else if (request_.has_options()) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "options are allowed in the first upload message only");
    }
    // Every image costs its descriptor bytes plus its bookkeeping
    // (kUploadImageOverheadBytes): many empty images are not free.
    std::size_t bytes = 0;
    for (int i = 0; i < request_.images_size(); ++i) {
      proto::DescriptorCount(request_.images(i),
                             "images[" + std::to_string(data_.num_images() + i) + "]");
      bytes += request_.images(i).size() + kUploadImageOverheadBytes;
    }
    if (reserved_ + bytes > env_.max_upload_bytes) {
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          "upload exceeds the server's limit of " +
                              std::to_string(env_.max_upload_bytes >> 20) +
                              " MiB (descriptor bytes plus " +
                              std::to_string(kUploadImageOverheadBytes) + " bytes per image)");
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
    job_id_ = env_.jobs->Submit(std::move(data_), options_, reserved_);
    reserved_ = 0;  // Now owned by the job.
    response_->set_job_id(job_id_);
    response_->set_images(images);
    response_->set_descriptors(descriptors);
    spdlog::info("training {} queued: {} images, {} descriptors, k={} L={}", job_id_, images,
                 descriptors, options_.k, options_.L);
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
  TrainingJobOptions options_;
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
            env_.jobs->Subscribe(job_id, [this](const TrainingJob& update) { OnUpdate(update); });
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
    if (sent_final_) {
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
  void OnUpdate(const TrainingJob& update) {
    std::lock_guard lock(mutex_);
    pending_ = update;
    if (!writing_ && !finished_) WriteNextLocked();
  }

  void WriteNextLocked() {
    if (!pending_.has_value() || finished_) return;
    sent_.Clear();
    proto::ToProto(*pending_, &sent_);
    sent_final_ = IsFinal(pending_->state);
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
  std::optional<TrainingJob> pending_;  // The latest status not yet written.
  v1::JobStatus sent_;                  // Held by gRPC until OnWriteDone.
  bool sent_final_ = false;
  bool writing_ = false;
  bool finished_ = false;
};

// Bounds of DownloadRequest.chunk_bytes (0 = kDefaultChunkBytes).
constexpr std::size_t kMinChunkBytes = 4u << 10;
constexpr std::size_t kMaxChunkBytes = 4u << 20;
constexpr std::size_t kDefaultChunkBytes = 1u << 20;

using SharedFile = std::shared_ptr<const std::vector<std::uint8_t>>;

// The serialised files of vocabularies being downloaded: concurrent downloads
// of one vocabulary in one format share one immutable buffer, freed when the
// last of them ends.
class SerializedFiles {
 public:
  SharedFile Get(const VocabularyPtr& vocabulary, VocabularyFormat format) {
    const Key key{vocabulary.get(), static_cast<int>(format)};
    {
      std::lock_guard lock(mutex_);
      auto it = files_.find(key);
      if (it != files_.end()) {
        if (SharedFile file = it->second.file.lock();
            file != nullptr && it->second.vocabulary.lock() == vocabulary) {
          return file;
        }
      }
    }
    auto file =
        std::make_shared<const std::vector<std::uint8_t>>(SerializeVocabulary(*vocabulary, format));
    std::lock_guard lock(mutex_);
    for (auto it = files_.begin(); it != files_.end();) {  // Drop expired entries.
      it = it->second.file.expired() ? files_.erase(it) : std::next(it);
    }
    files_[key] = Entry{vocabulary, file};
    return file;
  }

 private:
  using Key = std::pair<const Vocabulary*, int>;
  struct Entry {
    std::weak_ptr<const Vocabulary> vocabulary;
    std::weak_ptr<const std::vector<std::uint8_t>> file;
  };
  std::mutex mutex_;
  std::map<Key, Entry> files_;
};

class DownloadReactor : public grpc::ServerWriteReactor<v1::VocabularyChunk> {
 public:
  DownloadReactor(const ServiceContext& env, grpc::CallbackServerContext* context,
                  const v1::DownloadRequest& request, SerializedFiles* files)
      : record_(env.stats, "DownloadVocabulary", context) {
    grpc::Status status = env.authorizer->Check(*context, Role::kTrain);
    if (status.ok()) {
      status = Guarded([&] {
        if (request.chunk_bytes() != 0 &&
            (request.chunk_bytes() < kMinChunkBytes || request.chunk_bytes() > kMaxChunkBytes)) {
          return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                              "chunk_bytes: " + std::to_string(request.chunk_bytes()) +
                                  " (must be 0 for the default or " +
                                  std::to_string(kMinChunkBytes) + " to " +
                                  std::to_string(kMaxChunkBytes) + ")");
        }
        VocabularyPtr vocabulary = request.job_id().empty() ? env.vocabulary->Get()->vocabulary
                                                            : env.jobs->Result(request.job_id());
        const VocabularyFormat format =
            proto::FromProto(request.format()).value_or(VocabularyFormat::kNative);
        if (format != VocabularyFormat::kNative && format != VocabularyFormat::kOrbSlamText &&
            format != VocabularyFormat::kOrbSlamBinary) {
          return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                              "format: downloads are native, orbslam-txt or orbslam-bin");
        }
        file_ = files->Get(vocabulary, format);
        checksum_ = vocabulary->checksum();
        chunk_bytes_ = request.chunk_bytes() == 0 ? kDefaultChunkBytes : request.chunk_bytes();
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
    if (offset_ >= file_->size()) {
      End(grpc::Status::OK);
      return;
    }
    WriteNext();
  }

  void OnDone() override { delete this; }

 private:
  void WriteNext() {
    const std::size_t size = std::min(chunk_bytes_, file_->size() - offset_);
    chunk_.set_offset(offset_);
    chunk_.set_data(file_->data() + offset_, size);
    chunk_.set_total_bytes(file_->size());
    chunk_.set_vocabulary_checksum(checksum_);
    offset_ += size;
    if (offset_ >= file_->size() && size == 0) {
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
  SharedFile file_;
  std::uint32_t checksum_ = 0;
  std::size_t chunk_bytes_ = kDefaultChunkBytes;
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
      proto::ToProto(env_.jobs->Status(request->job_id()), response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ListJobs(grpc::CallbackServerContext* context,
                                     const v1::ListJobsRequest*,
                                     v1::ListJobsResponse* response) override {
    return Unary(env_, context, "ListJobs", Role::kTrain, [&] {
      for (const TrainingJob& job : env_.jobs->List()) proto::ToProto(job, response->add_jobs());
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
      proto::ToProto(env_.jobs->Cancel(request->job_id()), response);
      spdlog::info("training {} cancel requested", request->job_id());
      return grpc::Status::OK;
    });
  }

  grpc::ServerWriteReactor<v1::VocabularyChunk>* DownloadVocabulary(
      grpc::CallbackServerContext* context, const v1::DownloadRequest* request) override {
    return new DownloadReactor(env_, context, *request, &files_);
  }

  grpc::ServerUnaryReactor* ActivateVocabulary(grpc::CallbackServerContext* context,
                                               const v1::JobRequest* request,
                                               v1::InfoResponse* response) override {
    return Unary(env_, context, "ActivateVocabulary", Role::kAdmin, [&] {
      VocabularyPtr vocabulary = env_.jobs->Result(request->job_id());
      std::string source = "job:" + request->job_id();
      if (!env_.databases->data_dir().empty()) {
        // Recorded before it is served: a restart serves it again.
        source = PersistActiveVocabulary(env_.databases->data_dir(), *vocabulary);
      }
      ServedVocabularyPtr next =
          MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, source);
      ServedVocabularyPtr previous = env_.vocabulary->Swap(next);
      env_.jobs->SetActive(request->job_id());
      spdlog::info("now serving vocabulary {:08x} from {} (was {:08x})", vocabulary->checksum(),
                   request->job_id(), previous->vocabulary->checksum());
      proto::ToProto(DescribeServed(*next), response);
      return grpc::Status::OK;
    });
  }

 private:
  const ServiceContext& env_;
  SerializedFiles files_;  // Shared by concurrent downloads.
};

}  // namespace

std::unique_ptr<grpc::Service> MakeTrainingService(const ServiceContext& context) {
  return std::make_unique<TrainingServiceImpl>(context);
}

}  // namespace hbrb::server
