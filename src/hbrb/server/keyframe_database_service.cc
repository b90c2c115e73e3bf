// hbrb.v1.KeyFrameDatabaseService: ORB-SLAM's keyframe database
// (proto/hbrb/v1/keyframes.proto, docs/algorithms.md section 5), in memory.
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>
#include <string>
#include <unordered_set>
#include <vector>

#include "hbrb/keyframes/keyframe_registry.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/rpc/keyframe_convert.h"
#include "hbrb/server/call_helpers.h"
#include "hbrb/server/database_registry.h"
#include "hbrb/server/services.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"
#include "hbrb/v1/keyframes.grpc.pb.h"

namespace hbrb::server {
namespace {

using keyframes::HeldKeyFrameDatabase;
using keyframes::KeyFrameId;

// Descriptors of one keyframe (ORB-SLAM extracts a few thousand at most).
constexpr std::size_t kMaxKeyFrameDescriptors = std::size_t{1} << 16;

struct UsableKeyFrameDatabase {
  std::shared_ptr<HeldKeyFrameDatabase> database;
  ServedVocabularyPtr served;
};

UsableKeyFrameDatabase OpenUsable(const ServiceContext& env,
                                  const keyframes::KeyFrameRegistry& registry,
                                  const std::string& name) {
  UsableKeyFrameDatabase result{registry.Get(name), env.vocabulary->Get()};
  const std::uint32_t served = result.served->vocabulary->checksum();
  if (result.database->vocabulary_checksum() != served) {
    char message[320];
    std::snprintf(message, sizeof(message),
                  "keyframe database '%s' belongs to vocabulary %08x but %08x is served; serve "
                  "that vocabulary again or drop and recreate the database",
                  proto::Abbreviate(name).c_str(), result.database->vocabulary_checksum(), served);
    throw Error(ErrorCode::kFailedPrecondition, message);
  }
  return result;
}

void Describe(const HeldKeyFrameDatabase& database, std::uint32_t served,
              v1::KeyFrameDatabaseInfo* out) {
  out->set_name(database.name());
  out->set_keyframes(database.size());
  out->set_words(database.postings());
  out->set_vocabulary_checksum(database.vocabulary_checksum());
  out->set_usable(database.vocabulary_checksum() == served);
}

// A client's bag: valid, within the vocabulary and the per-bag limit (checked
// before the bag is converted).
BowVector RequestBow(const v1::BowVector& bow, const Vocabulary& vocabulary,
                     const keyframes::KeyFrameDatabaseLimits& limits) {
  const std::size_t words = static_cast<std::size_t>(bow.words_size());
  if (words > limits.max_words_per_keyframe) {
    throw Error(ErrorCode::kResourceExhausted, "bow: " + std::to_string(words) +
                                                   " words, more than the limit of " +
                                                   std::to_string(limits.max_words_per_keyframe));
  }
  BowVector result = proto::FromProto(bow, "bow");
  CheckWords(result, vocabulary, "bow");
  return result;
}

template <typename Ids>
void CheckIdCount(const Ids& ids, const keyframes::KeyFrameDatabaseLimits& limits,
                  const char* field) {
  if (static_cast<std::size_t>(ids.size()) > limits.max_excluded) {
    throw Error(ErrorCode::kResourceExhausted,
                std::string(field) + ": " + std::to_string(ids.size()) +
                    " ids, more than the limit of " + std::to_string(limits.max_excluded));
  }
}

class KeyFrameDatabaseServiceImpl final : public v1::KeyFrameDatabaseService::CallbackService {
 public:
  explicit KeyFrameDatabaseServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerUnaryReactor* CreateKeyFrameDatabase(grpc::CallbackServerContext* context,
                                                   const v1::CreateKeyFrameDatabaseRequest* request,
                                                   v1::KeyFrameDatabaseInfo* response) override {
    return Unary(env_, context, "CreateKeyFrameDatabase", Role::kWrite, [&] {
      CheckRoutedDatabase(*context, request->name());
      DatabaseRegistry::ValidateName(request->name());
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      auto database = registry_.Create(request->name(), served->vocabulary->checksum(),
                                       served->vocabulary->scoring());
      Describe(*database, served->vocabulary->checksum(), response);
      spdlog::info("keyframe database '{}' created", request->name());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* DropKeyFrameDatabase(grpc::CallbackServerContext* context,
                                                 const v1::KeyFrameDatabaseRequest* request,
                                                 v1::DropKeyFrameDatabaseResponse*) override {
    return Unary(env_, context, "DropKeyFrameDatabase", Role::kAdmin, [&] {
      CheckRoutedDatabase(*context, request->name());
      registry_.Drop(request->name());
      spdlog::info("keyframe database '{}' dropped", proto::Abbreviate(request->name()));
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* GetKeyFrameDatabase(grpc::CallbackServerContext* context,
                                                const v1::KeyFrameDatabaseRequest* request,
                                                v1::KeyFrameDatabaseInfo* response) override {
    return Unary(env_, context, "GetKeyFrameDatabase", Role::kRead, [&] {
      CheckRoutedDatabase(*context, request->name());
      Describe(*registry_.Get(request->name()), env_.vocabulary->Get()->vocabulary->checksum(),
               response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ListKeyFrameDatabases(
      grpc::CallbackServerContext* context, const v1::ListKeyFrameDatabasesRequest*,
      v1::ListKeyFrameDatabasesResponse* response) override {
    return Unary(env_, context, "ListKeyFrameDatabases", Role::kRead, [&] {
      const std::uint32_t served = env_.vocabulary->Get()->vocabulary->checksum();
      for (const auto& database : registry_.List()) {
        Describe(*database, served, response->add_databases());
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* AddKeyFrame(grpc::CallbackServerContext* context,
                                        const v1::AddKeyFrameRequest* request,
                                        v1::AddKeyFrameResponse* response) override {
    return Unary(env_, context, "AddKeyFrame", Role::kWrite, [&] {
      CheckRoutedDatabase(*context, request->database());
      UsableKeyFrameDatabase target = OpenUsable(env_, registry_, request->database());
      BowVector bow =
          RequestBow(request->bow(), *target.served->vocabulary, registry_.limits().database);
      target.database->Add(request->id(), std::move(bow));
      response->set_vocabulary_checksum(target.database->vocabulary_checksum());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* EraseKeyFrame(grpc::CallbackServerContext* context,
                                          const v1::EraseKeyFrameRequest* request,
                                          v1::EraseKeyFrameResponse*) override {
    return Unary(env_, context, "EraseKeyFrame", Role::kWrite, [&] {
      CheckRoutedDatabase(*context, request->database());
      registry_.Get(request->database())->Erase(request->id());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ClearKeyFrames(grpc::CallbackServerContext* context,
                                           const v1::KeyFrameDatabaseRequest* request,
                                           v1::ClearKeyFramesResponse*) override {
    return Unary(env_, context, "ClearKeyFrames", Role::kWrite, [&] {
      CheckRoutedDatabase(*context, request->name());
      registry_.Get(request->name())->Clear();
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* FindSharing(grpc::CallbackServerContext* context,
                                        const v1::FindSharingRequest* request,
                                        v1::FindSharingResponse* response) override {
    return Unary(env_, context, "FindSharing", Role::kRead, [&] {
      CheckRoutedDatabase(*context, request->database());
      const keyframes::KeyFrameDatabaseLimits& limits = registry_.limits().database;
      CheckIdCount(request->excluded(), limits, "excluded");
      UsableKeyFrameDatabase target = OpenUsable(env_, registry_, request->database());
      const BowVector bow = RequestBow(request->bow(), *target.served->vocabulary, limits);
      const std::unordered_set<KeyFrameId> excluded(request->excluded().begin(),
                                                    request->excluded().end());
      proto::ToProto(target.database->FindSharing(bow, excluded), response->mutable_sharing());
      response->set_vocabulary_checksum(target.database->vocabulary_checksum());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ProcessKeyFrame(grpc::CallbackServerContext* context,
                                            const v1::ProcessKeyFrameRequest* request,
                                            v1::ProcessKeyFrameResponse* response) override {
    const Role role = request->query_only() ? Role::kRead : Role::kWrite;
    return Unary(env_, context, "ProcessKeyFrame", role, [&] {
      CheckRoutedDatabase(*context, request->database());
      const keyframes::KeyFrameDatabaseLimits& limits = registry_.limits().database;
      CheckIdCount(request->connected(), limits, "connected");
      const std::size_t n = proto::DescriptorCount(request->descriptors(), "descriptors");
      if (n > kMaxKeyFrameDescriptors) {
        throw Error(ErrorCode::kResourceExhausted,
                    "descriptors: " + std::to_string(n) + ", more than the limit of " +
                        std::to_string(kMaxKeyFrameDescriptors) + " per keyframe");
      }
      if (request->levelsup() > static_cast<std::uint32_t>(kMaxDepth)) {
        throw Error(ErrorCode::kInvalidArgument,
                    "levelsup: " + std::to_string(request->levelsup()) + " (must be 0 to " +
                        std::to_string(kMaxDepth) + "; >= L means the root)");
      }
      UsableKeyFrameDatabase target = OpenUsable(env_, registry_, request->database());
      const Vocabulary& vocabulary = *target.served->vocabulary;
      BowVector bow;
      FeatureVector features;
      vocabulary.Transform(proto::DescriptorData(request->descriptors()), n, &bow,
                           request->with_features() ? &features : nullptr,
                           static_cast<int>(request->levelsup()));
      proto::ToProto(bow, response->mutable_bow());
      if (request->with_features()) proto::ToProto(features, response->mutable_features());
      const std::vector<KeyFrameId> connected(request->connected().begin(),
                                              request->connected().end());
      std::vector<std::pair<KeyFrameId, float>> connected_scores;
      proto::ToProto(target.database->QueryThenAdd(request->id(), std::move(bow), connected,
                                                   request->query_only(), &connected_scores),
                     response->mutable_sharing());
      for (const auto& [id, score] : connected_scores) {
        response->add_connected_ids(id);
        response->add_connected_scores(score);
      }
      response->set_added(!request->query_only());
      response->set_vocabulary_checksum(vocabulary.checksum());
      return grpc::Status::OK;
    });
  }

 private:
  const ServiceContext& env_;
  keyframes::KeyFrameRegistry registry_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeKeyFrameDatabaseService(const ServiceContext& context) {
  return std::make_unique<KeyFrameDatabaseServiceImpl>(context);
}

}  // namespace hbrb::server
