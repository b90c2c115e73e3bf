// hbrb.v1.VocabularyService: what is served, transforms and scores.
#include <grpcpp/grpcpp.h>

#include <optional>
#include <string>

#include "hbrb/core/scoring.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/call_helpers.h"
#include "hbrb/server/services.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::server {
namespace {

void TransformOne(const Vocabulary& vocabulary, const v1::TransformRequest& request,
                  const std::string& field, v1::TransformResponse* response) {
  const std::size_t n = proto::DescriptorCount(request.descriptors(), field);
  if (request.levelsup() > static_cast<std::uint32_t>(kMaxDepth)) {
    throw Error(ErrorCode::kInvalidArgument, "levelsup: " + std::to_string(request.levelsup()) +
                                                 " (must be 0 to " + std::to_string(kMaxDepth) +
                                                 "; >= L means the root)");
  }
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

// A keyframe stream: read one request, write its response, repeat.
class TransformStreamReactor
    : public grpc::ServerBidiReactor<v1::TransformRequest, v1::TransformResponse> {
 public:
  TransformStreamReactor(const ServiceContext& env, grpc::CallbackServerContext* context)
      : env_(env), context_(context), record_(env.stats, "TransformStream", context) {
    grpc::Status status = env_.authorizer->Check(*context, Role::kRead);
    if (!status.ok()) {
      End(status);
      return;
    }
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      End(grpc::Status::OK);
      return;
    }
    response_.Clear();
    grpc::Status status = Guarded([&] {
      // Checked per message: the served vocabulary may be swapped mid-stream.
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      grpc::Status expected = CheckExpectedVocabulary(*context_, *served->vocabulary);
      if (!expected.ok()) return expected;
      TransformOne(*served->vocabulary, request_, "descriptors", &response_);
      return grpc::Status::OK;
    });
    if (!status.ok()) {
      End(status);
      return;
    }
    StartWrite(&response_);
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      End(grpc::Status(grpc::StatusCode::CANCELLED, "stream closed by the client"));
      return;
    }
    StartRead(&request_);
  }

  void OnDone() override {
    record_.Done(status_);
    delete this;
  }

 private:
  // Finishes the stream with `status`, which its record counts.
  void End(const grpc::Status& status) {
    status_ = status;
    Finish(status);
  }

  const ServiceContext& env_;
  grpc::CallbackServerContext* context_;
  CallRecord record_;
  v1::TransformRequest request_;
  v1::TransformResponse response_;
  grpc::Status status_;
};

class VocabularyServiceImpl final : public v1::VocabularyService::CallbackService {
 public:
  explicit VocabularyServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerUnaryReactor* Info(grpc::CallbackServerContext* context, const v1::InfoRequest*,
                                 v1::InfoResponse* response) override {
    return Unary(env_, context, "Info", Role::kRead, [&] {
      proto::ToProto(DescribeServed(*env_.vocabulary->Get()), response);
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

}  // namespace

std::unique_ptr<grpc::Service> MakeVocabularyService(const ServiceContext& context) {
  return std::make_unique<VocabularyServiceImpl>(context);
}

}  // namespace hbrb::server
