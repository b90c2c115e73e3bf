// ORB-SLAM's keyframe database as a service: the client library's
// DetectLoopCandidates, DetectRelocalizationCandidates and ProcessKeyFrame
// against a real server give the brute-force reference's candidates, on
// random graphs and on the RTAB-Map walk; every client number is bounded.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "client_test_server.h"
#include "hbrb/client/connection_impl.h"
#include "hbrb/client/dbow2_compat.h"
#include "hbrb/client/keyframe_database_client.h"
#include "hbrb/v1/keyframes.grpc.pb.h"
#include "keyframe_oracle.h"
#include "loops_test_util.h"

namespace hbrb {
namespace {

using client::Connection;
using client::KeyFrameDatabaseClient;
using client::KeyFrameId;

dbow2::BowVector ToMap(const BowVector& bow) {
  dbow2::BowVector map;
  client::BowToMap(bow, &map);
  return map;
}

TEST(KeyFrameServiceTest, SameCandidatesAsTheReferenceOnRandomGraphs) {
  const VocabularyPtr vocabulary = testing::RandomTestVocabulary(21, 6, 3);  // 216 words.
  testing::ClientTestServer server(vocabulary);
  const Connection connection = Connection::Open(server.Options());
  KeyFrameDatabaseClient database(connection, "random");
  std::mt19937 rng(5);
  std::vector<testing::OracleKeyFrame> held;
  std::map<KeyFrameId, std::vector<KeyFrameId>> graph;
  const auto covisibles = [&graph](KeyFrameId id) {
    auto it = graph.find(id);
    return it == graph.end() ? std::vector<KeyFrameId>{} : it->second;
  };
  int nonempty = 0;
  for (KeyFrameId id = 0; id < 150; ++id) {
    const std::vector<std::uint8_t> packed =
        testing::RandomDescriptors(20 + rng() % 60, static_cast<std::uint32_t>(id) + 500);
    // A random covisibility graph: some earlier keyframes, random order.
    std::vector<KeyFrameId> connected;
    for (const auto& k : held) {
      if (rng() % 8 == 0) connected.push_back(k.id);
    }
    std::shuffle(connected.begin(), connected.end(), rng);
    graph[id] = connected;
    for (KeyFrameId other : connected) graph[other].insert(graph[other].begin(), id);

    BowVector bow;
    vocabulary->Transform(packed.data(), packed.size() / 32, &bow);
    const std::set<KeyFrameId> excluded(connected.begin(), connected.end());
    if (id % 2 == 0) {
      // One round trip: min_score from the connected keyframes, as LoopClosing.
      float min_score = 1.0f;
      for (const auto& k : held) {
        if (excluded.count(k.id)) {
          min_score =
              std::min(min_score, static_cast<float>(Score(bow, k.bow, vocabulary->scoring())));
        }
      }
      std::set<KeyFrameId> excluded_self = excluded;
      excluded_self.insert(id);
      const std::vector<std::uint64_t> expected = testing::OracleCandidates(
          held, bow, excluded_self, true, min_score, vocabulary->scoring(), covisibles);
      const client::ProcessedKeyFrame processed =
          database.ProcessKeyFrame(id, packed.data(), packed.size() / 32, connected, covisibles);
      EXPECT_EQ(processed.bow, ToMap(bow));
      EXPECT_FLOAT_EQ(processed.min_score, min_score);
      EXPECT_EQ(processed.loop_candidates, expected) << "keyframe " << id;
      EXPECT_TRUE(processed.added);
      nonempty += !expected.empty();
    } else {
      const float min_score = std::uniform_real_distribution<float>(0.0f, 0.3f)(rng);
      std::set<KeyFrameId> excluded_self = excluded;
      excluded_self.insert(id);
      EXPECT_EQ(database.DetectLoopCandidates(id, ToMap(bow), connected, min_score, covisibles),
                testing::OracleCandidates(held, bow, excluded_self, true, min_score,
                                          vocabulary->scoring(), covisibles))
          << "keyframe " << id;
      database.add(id, ToMap(bow));
    }
    held.push_back({id, bow});
    // Relocalisation with a fresh frame.
    const std::vector<std::uint8_t> frame =
        testing::RandomDescriptors(50, 9000 + static_cast<std::uint32_t>(id));
    BowVector frame_bow;
    vocabulary->Transform(frame.data(), 50, &frame_bow);
    const std::vector<KeyFrameId> reloc =
        database.DetectRelocalizationCandidates(ToMap(frame_bow), covisibles);
    EXPECT_EQ(reloc, testing::OracleCandidates(held, frame_bow, {}, false, 0.0f,
                                               vocabulary->scoring(), covisibles));
    // Erase now and then (ORB-SLAM erases culled keyframes).
    if (id % 17 == 16) {
      const KeyFrameId victim = held[rng() % held.size()].id;
      database.erase(victim);
      held.erase(
          std::find_if(held.begin(), held.end(), [&](const auto& k) { return k.id == victim; }));
    }
  }
  EXPECT_EQ(database.size(), held.size());
  EXPECT_GT(nonempty, 20);
}

// The RTAB-Map walk as ORB-SLAM would see it: every frame a keyframe, the
// covisible keyframes its temporal neighbours (closer first).
TEST(KeyFrameServiceTest, SameCandidatesAsTheReferenceOnTheRtabmapWalk) {
  const VocabularyPtr vocabulary = testing::InteropVocabulary();
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  if (vocabulary == nullptr || frames.empty()) {
    GTEST_SKIP() << "shared data missing: " << testing::DataDir()
                 << "/interop/dbow3-k10L5 or /eval/rtabmap-loops (set HBRB_DATA_DIR)";
  }
  testing::ClientTestServer server(vocabulary);
  const Connection connection = Connection::Open(server.Options());
  KeyFrameDatabaseClient database(connection, "rtabmap");
  const auto neighbours = [&](KeyFrameId id, std::size_t count) {
    std::vector<KeyFrameId> result;
    for (KeyFrameId d = 1; result.size() < count && d <= count; ++d) {
      if (id >= d) result.push_back(id - d);
      if (id + d < frames.size()) result.push_back(id + d);
    }
    return result;
  };
  const auto covisibles = [&](KeyFrameId id) { return neighbours(id, 6); };
  std::vector<testing::OracleKeyFrame> held;
  std::size_t loops_found = 0;
  for (KeyFrameId id = 0; id < frames.size(); ++id) {
    const std::vector<std::uint8_t>& packed = frames[id].descriptors;
    std::vector<KeyFrameId> connected;
    for (KeyFrameId n : neighbours(id, 3)) {
      if (n < id) connected.push_back(n);
    }
    BowVector bow;
    vocabulary->Transform(packed.data(), packed.size() / 32, &bow, nullptr, 0);
    float min_score = 1.0f;
    for (KeyFrameId n : connected) {
      min_score =
          std::min(min_score, static_cast<float>(Score(bow, held[n].bow, vocabulary->scoring())));
    }
    std::set<KeyFrameId> excluded(connected.begin(), connected.end());
    excluded.insert(id);
    const auto expected = testing::OracleCandidates(held, bow, excluded, true, min_score,
                                                    vocabulary->scoring(), covisibles);
    const client::ProcessedKeyFrame processed =
        database.ProcessKeyFrame(id, packed.data(), packed.size() / 32, connected, covisibles);
    EXPECT_EQ(processed.loop_candidates, expected) << "frame " << id;
    EXPECT_EQ(processed.bow, ToMap(bow));
    loops_found += !expected.empty();
    held.push_back({id, bow});
  }
  EXPECT_GT(loops_found, 10u);
  for (KeyFrameId id = 0; id < frames.size(); id += 7) {
    BowVector bow;
    vocabulary->Transform(frames[id].descriptors.data(), frames[id].descriptors.size() / 32, &bow);
    const auto reloc = database.DetectRelocalizationCandidates(ToMap(bow), covisibles);
    EXPECT_EQ(reloc, testing::OracleCandidates(held, bow, {}, false, 0.0f, vocabulary->scoring(),
                                               covisibles));
    // The frame itself is held (score 1): its place comes back.
    EXPECT_TRUE(std::any_of(reloc.begin(), reloc.end(),
                            [&](KeyFrameId r) { return r + 6 >= id && r <= id + 6; }))
        << "frame " << id;
  }
}

// Raw stubs: what a hostile client could send.
class KeyFrameBoundsTest : public ::testing::Test {
 protected:
  KeyFrameBoundsTest()
      : server_(testing::RandomTestVocabulary(2)),
        channel_(grpc::CreateChannel(server_.Options().server, grpc::InsecureChannelCredentials())),
        stub_(v1::KeyFrameDatabaseService::NewStub(channel_)) {
    v1::CreateKeyFrameDatabaseRequest request;
    request.set_name("db");
    v1::KeyFrameDatabaseInfo info;
    grpc::ClientContext context;
    EXPECT_TRUE(stub_->CreateKeyFrameDatabase(&context, request, &info).ok());
  }
  testing::ClientTestServer server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::KeyFrameDatabaseService::Stub> stub_;
};

TEST_F(KeyFrameBoundsTest, EveryClientNumberIsBounded) {
  {  // Words per bag.
    v1::AddKeyFrameRequest request;
    request.set_database("db");
    for (int i = 0; i < (1 << 16) + 1; ++i) {
      request.mutable_bow()->add_words(static_cast<std::uint32_t>(i));
      request.mutable_bow()->add_values(1.0);
    }
    v1::AddKeyFrameResponse response;
    grpc::ClientContext context;
    const grpc::Status status = stub_->AddKeyFrame(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
  }
  {  // Word ids beyond the vocabulary.
    v1::AddKeyFrameRequest request;
    request.set_database("db");
    request.mutable_bow()->add_words(1u << 30);
    request.mutable_bow()->add_values(1.0);
    v1::AddKeyFrameResponse response;
    grpc::ClientContext context;
    EXPECT_EQ(stub_->AddKeyFrame(&context, request, &response).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  {  // Excluded ids.
    v1::FindSharingRequest request;
    request.set_database("db");
    for (int i = 0; i < (1 << 16) + 1; ++i) request.add_excluded(static_cast<std::uint64_t>(i));
    v1::FindSharingResponse response;
    grpc::ClientContext context;
    EXPECT_EQ(stub_->FindSharing(&context, request, &response).error_code(),
              grpc::StatusCode::RESOURCE_EXHAUSTED);
  }
  {  // Connected ids, descriptors per keyframe, levelsup.
    v1::ProcessKeyFrameRequest request;
    request.set_database("db");
    for (int i = 0; i < (1 << 16) + 1; ++i) request.add_connected(static_cast<std::uint64_t>(i));
    v1::ProcessKeyFrameResponse response;
    grpc::ClientContext context;
    EXPECT_EQ(stub_->ProcessKeyFrame(&context, request, &response).error_code(),
              grpc::StatusCode::RESOURCE_EXHAUSTED);
    request.clear_connected();
    request.set_descriptors(std::string(32 * ((1 << 16) + 1), '\0'));
    grpc::ClientContext context2;
    EXPECT_EQ(stub_->ProcessKeyFrame(&context2, request, &response).error_code(),
              grpc::StatusCode::RESOURCE_EXHAUSTED);
    request.set_descriptors(std::string(32, '\0'));
    request.set_levelsup(11);
    grpc::ClientContext context3;
    EXPECT_EQ(stub_->ProcessKeyFrame(&context3, request, &response).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  {  // Databases.
    int created = 1;
    grpc::Status status;
    for (; created < 100; ++created) {
      v1::CreateKeyFrameDatabaseRequest request;
      request.set_name("db" + std::to_string(created));
      v1::KeyFrameDatabaseInfo info;
      grpc::ClientContext context;
      status = stub_->CreateKeyFrameDatabase(&context, request, &info);
      if (!status.ok()) break;
    }
    EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_EQ(created, 64);
  }
  {  // Names.
    v1::CreateKeyFrameDatabaseRequest request;
    request.set_name("../etc");
    v1::KeyFrameDatabaseInfo info;
    grpc::ClientContext context;
    EXPECT_EQ(stub_->CreateKeyFrameDatabase(&context, request, &info).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
}

}  // namespace
}  // namespace hbrb
