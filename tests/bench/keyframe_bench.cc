// One keyframe in one round trip over loopback: an in-process hbrb_server with
// a full k=10, L=5 tree (100,000 words) and a keyframe database of 10,000
// keyframes; each iteration sends a new keyframe of 1000 descriptors, which
// the server transforms, queries for loop candidates (ORB-SLAM's steps 1-2)
// and adds. Compared in the same run:
//   - ProcessKeyFrameRaw: the generated stub, answer left as messages;
//   - ProcessKeyFrameAdapter: KeyFrameDatabaseClient::ProcessKeyFrame, DBoW2
//     maps filled and ORB-SLAM's steps 3-4 run on the client;
//   - SeparateCallsAdapter: the same through the DBoW2 adapter in three round
//     trips (remote transform, DetectLoopCandidates, add), as a client
//     without the combined call would do it;
//   - Transform1000: a plain Transform round trip, the floor of any of them;
//   - QueryThenAddInProcess: the library's share of ProcessKeyFrame alone (a
//     copy of the database in this process: transform, steps 1-2, scores of
//     the connected keyframes, add), no RPC.
// The database is kept at 10,000 keyframes (each iteration's keyframe is
// erased again, outside the timing).
//
// Run: keyframe_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
// Counters p50_us / p99_us are the per-keyframe latency percentiles of a run.
#include <benchmark/benchmark.h>
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <chrono>

#include "hbrb/client/client.h"
#include "hbrb/client/dbow2_compat.h"
#include "hbrb/client/keyframe_database_client.h"
#include "hbrb/keyframes/keyframe_registry.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/server.h"
#include "hbrb/v1/keyframes.grpc.pb.h"
#include "test_support.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;
using client::KeyFrameId;

constexpr KeyFrameId kHeldKeyFrames = 10000;

struct Fixture {
  VocabularyPtr vocabulary;
  std::unique_ptr<server::Server> server;
  client::ClientOptions options;
  std::vector<std::vector<std::uint8_t>> inputs;  // 1000 descriptors each, not in the database.
  keyframes::KeyFrameRegistry registry;           // The same keyframes, in this process.
  std::shared_ptr<keyframes::HeldKeyFrameDatabase> local;

  Fixture() {
    vocabulary = Vocabulary::FromSpec(testing::FullTreeSpec(10, 5, 2024), "full k10 L5");
    server::ServerOptions server_options;
    server_options.listen = "127.0.0.1:0";
    server_options.access_log = false;  // Timed calls, not their log lines.
    server = std::make_unique<server::Server>(
        server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "bench"),
        server_options, server::TrainerFunction{});
    server->Start();
    options.server = "127.0.0.1:" + std::to_string(server->port());
    client::Client client(options);
    auto stub = v1::KeyFrameDatabaseService::NewStub(client.channel());
    v1::CreateKeyFrameDatabaseRequest create;
    create.set_name("bench");
    v1::KeyFrameDatabaseInfo info;
    client.Call("CreateKeyFrameDatabase", [&](grpc::ClientContext& context) {
      return stub->CreateKeyFrameDatabase(&context, create, &info);
    });
    local = registry.Create("bench", vocabulary->checksum(), vocabulary->scoring());
    for (KeyFrameId id = 0; id < kHeldKeyFrames; ++id) {
      const std::vector<std::uint8_t> packed =
          testing::RandomDescriptors(1000, static_cast<std::uint32_t>(id) + 1);
      BowVector bow;
      vocabulary->Transform(packed.data(), 1000, &bow);
      v1::AddKeyFrameRequest add;
      add.set_database("bench");
      add.set_id(id);
      proto::ToProto(bow, add.mutable_bow());
      v1::AddKeyFrameResponse added;
      client.Call("AddKeyFrame", [&](grpc::ClientContext& context) {
        return stub->AddKeyFrame(&context, add, &added);
      });
      local->Add(id, std::move(bow));
    }
    for (std::uint32_t i = 0; i < 64; ++i) {
      inputs.push_back(testing::RandomDescriptors(1000, 900000 + i));
    }
  }
};

Fixture& Shared() {
  static Fixture* fixture = new Fixture();
  return *fixture;
}

// ORB-SLAM-like covisibility: temporal neighbours, closer first.
std::vector<KeyFrameId> Neighbours(KeyFrameId id) {
  std::vector<KeyFrameId> result;
  for (KeyFrameId d = 1; d <= 5; ++d) {
    if (id >= d) result.push_back(id - d);
    if (id + d < kHeldKeyFrames) result.push_back(id + d);
  }
  return result;
}

void Report(benchmark::State& state, std::vector<double> micros) {
  std::sort(micros.begin(), micros.end());
  auto at = [&](double q) { return micros[static_cast<std::size_t>(q * (micros.size() - 1))]; };
  state.counters["p50_us"] = at(0.50);
  state.counters["p99_us"] = at(0.99);
}

// The new keyframe's id and its connected keyframes (the last five held).
constexpr KeyFrameId kNewId = kHeldKeyFrames + 1;
const std::vector<KeyFrameId> kConnected = {kHeldKeyFrames - 1, kHeldKeyFrames - 2,
                                            kHeldKeyFrames - 3, kHeldKeyFrames - 4,
                                            kHeldKeyFrames - 5};

void BM_ProcessKeyFrameRaw(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.options);
  auto stub = v1::KeyFrameDatabaseService::NewStub(client.channel());
  std::vector<double> micros;
  std::size_t next = 0;
  std::size_t candidates = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    v1::ProcessKeyFrameRequest request;
    request.set_database("bench");
    request.set_id(kNewId);
    request.set_descriptors(input.data(), input.size());
    request.set_levelsup(4);
    request.set_with_features(true);
    request.mutable_connected()->Add(kConnected.begin(), kConnected.end());
    v1::ProcessKeyFrameResponse response;
    client.Call("ProcessKeyFrame", [&](grpc::ClientContext& context) {
      return stub->ProcessKeyFrame(&context, request, &response);
    });
    const double elapsed = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    micros.push_back(elapsed);
    state.SetIterationTime(elapsed * 1e-6);
    candidates += static_cast<std::size_t>(response.sharing().ids_size());
    v1::EraseKeyFrameRequest erase;
    erase.set_database("bench");
    erase.set_id(kNewId);
    v1::EraseKeyFrameResponse erased;
    client.Call("EraseKeyFrame", [&](grpc::ClientContext& context) {
      return stub->EraseKeyFrame(&context, erase, &erased);
    });
  }
  Report(state, micros);
  state.counters["scored"] =
      static_cast<double>(candidates) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_ProcessKeyFrameRaw)->UseManualTime()->Unit(benchmark::kMicrosecond);

void BM_ProcessKeyFrameAdapter(benchmark::State& state) {
  Fixture& fixture = Shared();
  const client::Connection connection = client::Connection::Open(fixture.options);
  client::KeyFrameDatabaseClient database(connection, "bench");
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    client::ProcessedKeyFrame processed =
        database.ProcessKeyFrame(kNewId, input.data(), 1000, kConnected, Neighbours);
    const double elapsed = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    micros.push_back(elapsed);
    state.SetIterationTime(elapsed * 1e-6);
    benchmark::DoNotOptimize(processed);
    database.erase(kNewId);
  }
  Report(state, micros);
}
BENCHMARK(BM_ProcessKeyFrameAdapter)->UseManualTime()->Unit(benchmark::kMicrosecond);

void BM_SeparateCallsAdapter(benchmark::State& state) {
  Fixture& fixture = Shared();
  const client::Connection connection = client::Connection::Open(fixture.options);
  const dbow2::Vocabulary vocabulary = dbow2::Vocabulary::Remote(connection);
  client::KeyFrameDatabaseClient database(connection, "bench");
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    dbow2::BowVector bow;
    dbow2::FeatureVector features;
    vocabulary.transform(input.data(), 1000, bow, features, 4);
    std::vector<KeyFrameId> candidates =
        database.DetectLoopCandidates(kNewId, bow, kConnected, 0.0f, Neighbours);
    database.add(kNewId, bow);
    const double elapsed = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    micros.push_back(elapsed);
    state.SetIterationTime(elapsed * 1e-6);
    benchmark::DoNotOptimize(candidates);
    database.erase(kNewId);
  }
  Report(state, micros);
}
BENCHMARK(BM_SeparateCallsAdapter)->UseManualTime()->Unit(benchmark::kMicrosecond);

void BM_Transform1000(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.options);
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    TransformResult result = client.Transform(input, true, 4);
    const double elapsed = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    micros.push_back(elapsed);
    state.SetIterationTime(elapsed * 1e-6);
    benchmark::DoNotOptimize(result);
  }
  Report(state, micros);
}
BENCHMARK(BM_Transform1000)->UseManualTime()->Unit(benchmark::kMicrosecond);

void BM_QueryThenAddInProcess(benchmark::State& state) {
  Fixture& fixture = Shared();
  std::vector<double> micros;
  std::size_t next = 0;
  const std::vector<keyframes::KeyFrameId> connected(kConnected.begin(), kConnected.end());
  std::vector<std::pair<keyframes::KeyFrameId, float>> connected_scores;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    BowVector bow;
    FeatureVector features;
    fixture.vocabulary->Transform(input.data(), 1000, &bow, &features, 4);
    keyframes::SharingKeyFrames sharing =
        fixture.local->QueryThenAdd(kNewId, std::move(bow), connected, false, &connected_scores);
    const double elapsed = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    micros.push_back(elapsed);
    state.SetIterationTime(elapsed * 1e-6);
    benchmark::DoNotOptimize(sharing);
    fixture.local->Erase(kNewId);
  }
  Report(state, micros);
}
BENCHMARK(BM_QueryThenAddInProcess)->UseManualTime()->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
