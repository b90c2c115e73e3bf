// hbrb.v1.TrainingService: training uploads, jobs, downloads and activation.
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/rpc/convert.h"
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
      options_ = proto::FromProto(request_.options());  // Validates.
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
      proto::ToProto(DescribeServed(*next), response);
      return grpc::Status::OK;
    });
  }

 private:
  const ServiceContext& env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeTrainingService(const ServiceContext& context) {
  return std::make_unique<TrainingServiceImpl>(context);
}

}  // namespace hbrb::server
