#include "hbrb/client/keyframe_database_client.h"

#include <grpcpp/grpcpp.h>

#include <algorithm>

#include "hbrb/client/connection_impl.h"
#include "hbrb/keyframes/keyframe_database.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/rpc/keyframe_convert.h"
#include "hbrb/util/limits.h"

namespace hbrb::client {
namespace {

keyframes::BestCovisibles Covisibles(const BestCovisibles& covisibles) {
  if (!covisibles) return {};
  return [&covisibles](keyframes::KeyFrameId id) { return covisibles(id); };
}

}  // namespace

void ProcessKeyFrameOptions::Check() const {
  if (levelsup < 0 || levelsup > kMaxDepth) {
    throw Error(ErrorCode::kInvalidArgument, "levelsup: " + std::to_string(levelsup) +
                                                 " (must be 0 to " + std::to_string(kMaxDepth) +
                                                 ")");
  }
  if (!(min_score >= 0)) {
    throw Error(ErrorCode::kInvalidArgument, "min_score: must be at least 0");
  }
}

KeyFrameDatabaseClient::KeyFrameDatabaseClient(const Connection& connection,
                                               const std::string& name)
    : connection_(connection), name_(name) {
  Connection::Impl& impl = connection_.impl();
  v1::CreateKeyFrameDatabaseRequest request;
  request.set_name(name);
  v1::KeyFrameDatabaseInfo info;
  try {
    impl.KeyFrameCall("CreateKeyFrameDatabase", name_, false,
                      [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                        return stub.CreateKeyFrameDatabase(&context, request, &info);
                      });
  } catch (const RpcError& e) {
    if (e.status_code() != grpc::StatusCode::ALREADY_EXISTS) throw;
    v1::KeyFrameDatabaseRequest get;
    get.set_name(name);
    impl.KeyFrameCall("GetKeyFrameDatabase", name_, true,
                      [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                        return stub.GetKeyFrameDatabase(&context, get, &info);
                      });
  }
  impl.CheckPinned(info.vocabulary_checksum(), "keyframe database '" + name + "'");
}

KeyFrameDatabaseClient::~KeyFrameDatabaseClient() = default;

void KeyFrameDatabaseClient::add(KeyFrameId id, const dbow2::BowVector& bow) {
  Connection::Impl& impl = connection_.impl();
  v1::AddKeyFrameRequest request;
  request.set_database(name_);
  request.set_id(id);
  proto::ToProto(BowFromMap(bow), request.mutable_bow());
  v1::AddKeyFrameResponse response;
  impl.KeyFrameCall("AddKeyFrame", name_, false,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.AddKeyFrame(&context, request, &response);
                    });
  impl.CheckPinned(response.vocabulary_checksum(), "AddKeyFrame");
}

void KeyFrameDatabaseClient::erase(KeyFrameId id) {
  Connection::Impl& impl = connection_.impl();
  v1::EraseKeyFrameRequest request;
  request.set_database(name_);
  request.set_id(id);
  v1::EraseKeyFrameResponse response;
  impl.KeyFrameCall("EraseKeyFrame", name_, false,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.EraseKeyFrame(&context, request, &response);
                    });
}

void KeyFrameDatabaseClient::clear() {
  Connection::Impl& impl = connection_.impl();
  v1::KeyFrameDatabaseRequest request;
  request.set_name(name_);
  v1::ClearKeyFramesResponse response;
  impl.KeyFrameCall("ClearKeyFrames", name_, true,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.ClearKeyFrames(&context, request, &response);
                    });
}

std::size_t KeyFrameDatabaseClient::size() const {
  Connection::Impl& impl = connection_.impl();
  v1::KeyFrameDatabaseRequest request;
  request.set_name(name_);
  v1::KeyFrameDatabaseInfo info;
  impl.KeyFrameCall("GetKeyFrameDatabase", name_, true,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.GetKeyFrameDatabase(&context, request, &info);
                    });
  return static_cast<std::size_t>(info.keyframes());
}

void KeyFrameDatabaseClient::drop() {
  Connection::Impl& impl = connection_.impl();
  v1::KeyFrameDatabaseRequest request;
  request.set_name(name_);
  v1::DropKeyFrameDatabaseResponse response;
  impl.KeyFrameCall("DropKeyFrameDatabase", name_, false,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.DropKeyFrameDatabase(&context, request, &response);
                    });
}

namespace {

keyframes::SharingKeyFrames FindSharing(Connection::Impl& impl, const std::string& database,
                                        const dbow2::BowVector& bow,
                                        const std::vector<KeyFrameId>& excluded) {
  v1::FindSharingRequest request;
  request.set_database(database);
  proto::ToProto(BowFromMap(bow), request.mutable_bow());
  request.mutable_excluded()->Add(excluded.begin(), excluded.end());
  v1::FindSharingResponse response;
  impl.KeyFrameCall("FindSharing", database, true,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.FindSharing(&context, request, &response);
                    });
  impl.CheckPinned(response.vocabulary_checksum(), "FindSharing");
  return proto::FromProto(response.sharing(), "FindSharing.sharing");
}

}  // namespace

std::vector<KeyFrameId> KeyFrameDatabaseClient::DetectLoopCandidates(
    KeyFrameId keyframe, const dbow2::BowVector& bow, const std::vector<KeyFrameId>& connected,
    float min_score, const BestCovisibles& covisibles) {
  std::vector<KeyFrameId> excluded = connected;
  excluded.push_back(keyframe);
  const keyframes::SharingKeyFrames sharing = FindSharing(connection_.impl(), name_, bow, excluded);
  std::vector<keyframes::KeyFrameId> candidates =
      keyframes::SelectLoopCandidates(sharing, min_score, Covisibles(covisibles));
  return std::vector<KeyFrameId>(candidates.begin(), candidates.end());
}

std::vector<KeyFrameId> KeyFrameDatabaseClient::DetectRelocalizationCandidates(
    const dbow2::BowVector& bow, const BestCovisibles& covisibles) {
  const keyframes::SharingKeyFrames sharing = FindSharing(connection_.impl(), name_, bow, {});
  std::vector<keyframes::KeyFrameId> candidates =
      keyframes::SelectRelocalizationCandidates(sharing, Covisibles(covisibles));
  return std::vector<KeyFrameId>(candidates.begin(), candidates.end());
}

ProcessedKeyFrame KeyFrameDatabaseClient::ProcessKeyFrame(KeyFrameId id,
                                                          const unsigned char* descriptors,
                                                          std::size_t n,
                                                          const std::vector<KeyFrameId>& connected,
                                                          const BestCovisibles& covisibles,
                                                          const ProcessKeyFrameOptions& options) {
  options.Check();
  Connection::Impl& impl = connection_.impl();
  v1::ProcessKeyFrameRequest request;
  request.set_database(name_);
  request.set_id(id);
  request.set_descriptors(descriptors, n * kDescriptorBytes);
  request.set_levelsup(static_cast<std::uint32_t>(options.levelsup));
  request.set_with_features(options.with_features);
  request.mutable_connected()->Add(connected.begin(), connected.end());
  request.set_query_only(!options.add);
  v1::ProcessKeyFrameResponse response;
  impl.KeyFrameCall("ProcessKeyFrame", name_, !options.add,
                    [&](v1::KeyFrameDatabaseService::Stub& stub, grpc::ClientContext& context) {
                      return stub.ProcessKeyFrame(&context, request, &response);
                    });
  impl.CheckPinned(response.vocabulary_checksum(), "ProcessKeyFrame");
  if (response.connected_ids_size() != response.connected_scores_size()) {
    throw Error(ErrorCode::kInvalidArgument,
                "ProcessKeyFrame: connected ids and scores of different lengths");
  }
  ProcessedKeyFrame result;
  BowToMap(proto::FromProto(response.bow(), "ProcessKeyFrame.bow"), &result.bow);
  if (options.with_features) FeaturesToMap(proto::FromProto(response.features()), &result.features);
  result.added = response.added();
  if (options.min_score_from_connected) {
    result.min_score = 1.0f;  // ORB-SLAM's LoopClosing starts at 1.
    for (float score : response.connected_scores())
      result.min_score = std::min(result.min_score, score);
  } else {
    result.min_score = options.min_score;
  }
  const keyframes::SharingKeyFrames sharing =
      proto::FromProto(response.sharing(), "ProcessKeyFrame.sharing");
  std::vector<keyframes::KeyFrameId> candidates =
      keyframes::SelectLoopCandidates(sharing, result.min_score, Covisibles(covisibles));
  result.loop_candidates.assign(candidates.begin(), candidates.end());
  return result;
}

}  // namespace hbrb::client
