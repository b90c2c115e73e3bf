// The service over loopback: an in-process hbrb_server on 127.0.0.1 and the
// C++ client. Transform of 1000 descriptors on a full k=10, L=6 tree (latency
// percentiles at low load, throughput with concurrent clients), Query on a
// 10,000-entry place database, Score of two vectors.
//
// Run: service_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
// Counters p50_us / p99_us are the per-call latency percentiles of a run.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <mutex>

#include "hbrb/io.h"
#include "hbrb/scoring.h"
#include "hbrb_client/client.h"
#include "hbrb_server/server.h"
#include "test_support.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;

struct Fixture {
  VocabularyPtr vocabulary;
  std::unique_ptr<server::Server> server;
  std::string address;
  std::vector<std::vector<std::uint8_t>> inputs;  // 1000 descriptors each.
  std::vector<BowVector> vectors;

  Fixture() {
    vocabulary = Vocabulary::FromSpec(testing::FullTreeSpec(10, 6, 2024), "full k10 L6");
    server::ServerOptions options;
    options.listen = "127.0.0.1:0";
    server = std::make_unique<server::Server>(
        server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "bench"), options,
        server::TrainerFunction{});
    server->Start();
    address = "127.0.0.1:" + std::to_string(server->port());
    for (std::uint32_t i = 0; i < 64; ++i) {
      inputs.push_back(testing::RandomDescriptors(1000, 500 + i));
      BowVector bow;
      vocabulary->Transform(inputs.back().data(), 1000, &bow);
      vectors.push_back(std::move(bow));
    }
  }

  client::ClientOptions Options() const {
    client::ClientOptions options;
    options.server = address;
    return options;
  }
};

Fixture& Shared() {
  static Fixture* fixture = new Fixture();
  return *fixture;
}

// Per-call latencies of all threads of one benchmark run.
class Latencies {
 public:
  void Add(const std::vector<double>& micros) {
    std::lock_guard lock(mutex_);
    all_.insert(all_.end(), micros.begin(), micros.end());
  }
  void Report(benchmark::State& state) {
    std::lock_guard lock(mutex_);
    if (all_.empty()) return;
    std::sort(all_.begin(), all_.end());
    auto at = [&](double q) { return all_[static_cast<std::size_t>(q * (all_.size() - 1))]; };
    state.counters["p50_us"] = at(0.50);
    state.counters["p99_us"] = at(0.99);
    all_.clear();
  }

 private:
  std::mutex mutex_;
  std::vector<double> all_;
};

Latencies& TransformLatencies() {
  static Latencies latencies;
  return latencies;
}

void BM_Transform1000(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  client.Transform(fixture.inputs[0]);  // Connect outside the timing.
  std::vector<double> micros;
  std::size_t next = static_cast<std::size_t>(state.thread_index()) * 7;
  for (auto _ : state) {
    const auto start = Clock::now();
    auto result = client.Transform(fixture.inputs[next++ % fixture.inputs.size()]);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(result);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  TransformLatencies().Add(micros);
  if (state.thread_index() == 0) TransformLatencies().Report(state);
}
// One client: low load. Several clients at once: saturation (req/s =
// items_per_second summed over threads).
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(1);
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(4);
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(8);

void BM_Query10k(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  static std::once_flag filled;
  std::call_once(filled, [&] {
    client.CreateDatabase("bench");
    for (std::uint32_t i = 0; i < 10000; ++i) {
      client.AddEntry("bench", fixture.vectors[i % fixture.vectors.size()]);
    }
  });
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const auto start = Clock::now();
    auto hits = client.Query("bench", fixture.vectors[next++ % fixture.vectors.size()]);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(hits);
  }
  Latencies latencies;
  latencies.Add(micros);
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_Query10k)->UseRealTime()->Unit(benchmark::kMillisecond);

void BM_ScoreVectors(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  std::size_t next = 0;
  for (auto _ : state) {
    const double score = client.Score(fixture.vectors[next % 64], fixture.vectors[(next + 1) % 64]);
    ++next;
    benchmark::DoNotOptimize(score);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_ScoreVectors)->UseRealTime();

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
