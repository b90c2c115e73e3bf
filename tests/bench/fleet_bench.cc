// Transform through the fleet's router against direct calls: 1, 2 and 3
// hbrb_server processes on this machine, called by the client library
// either directly (one address, or the address list balanced round-robin)
// or through nginx configured by deploy/nginx/render_config.sh. Every run
// makes the same calls: 4 client threads, 1000 descriptors per call, on a
// full k=10, L=5 tree (the shared data's DBoW3 k=10 L=5 vocabulary where it
// is present). Counters: calls_per_s, p50_ms, p99_ms of the run.
//
// Every process (servers, nginx, the client threads) shares this machine's
// cores: the figures say what the router costs, not what more machines give.
//
// Run: fleet_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "fleet.h"
#include "hbrb/client/client.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;
using testing::FleetRouter;
using testing::FleetServer;

constexpr int kThreads = 4;
constexpr int kCallsPerThread = 400;

// Servers and the router, kept across the runs of one benchmark.
struct Fleet {
  testing::TempDir dir;
  std::string vocabulary;
  std::vector<std::unique_ptr<FleetServer>> servers;
  std::unique_ptr<FleetRouter> router;

  Fleet() {
    const std::filesystem::path real = testing::DataPath("interop/dbow3-k10L5/vocabulary.yml.gz");
    if (!real.empty()) {
      vocabulary = real.string();
    } else {
      vocabulary = (dir.path() / "full.hbrb").string();
      SaveVocabulary(*Vocabulary::FromSpec(testing::FullTreeSpec(10, 5, 7), "full k10 L5"),
                     vocabulary, VocabularyFormat::kNative);
    }
    for (int i = 0; i < 3; ++i) {
      servers.push_back(
          std::make_unique<FleetServer>(vocabulary, dir.path() / ("server" + std::to_string(i))));
    }
    std::filesystem::create_directory(dir.path() / "router");
    router = std::make_unique<FleetRouter>(dir.path() / "router");
  }
  // The first `count` servers running, the rest stopped; the router over
  // the running ones.
  void Use(std::size_t count) {
    std::vector<std::string> addresses;
    for (std::size_t i = 0; i < servers.size(); ++i) {
      if (i < count && !servers[i]->running()) servers[i]->Start();
      if (i >= count && servers[i]->running()) servers[i]->Stop();
      if (i < count) addresses.push_back(servers[i]->address());
    }
    router->Start(addresses, addresses);
  }
  std::string Direct(std::size_t count) const {
    std::string list;
    for (std::size_t i = 0; i < count; ++i) {
      if (i > 0) list += ',';
      list += servers[i]->address();
    }
    return list;
  }
};

// Destroyed at exit, which stops its processes.
Fleet& Shared() {
  static Fleet fleet;
  return fleet;
}

// range(0): servers; range(1): 1 = through nginx, 0 = direct.
void BM_FleetTransform(benchmark::State& state) {
  if (FleetRouter::Binary().empty()) {
    state.SkipWithError("nginx missing (scripts/install_deps.sh installs nginx-light)");
    return;
  }
  const auto count = static_cast<std::size_t>(state.range(0));
  const bool routed = state.range(1) == 1;
  Fleet& fleet = Shared();
  fleet.Use(count);
  client::ClientOptions options;
  options.server = routed ? fleet.router->address() : fleet.Direct(count);
  options.deadline = std::chrono::milliseconds(60000);
  std::vector<std::unique_ptr<client::Client>> clients;
  std::vector<std::vector<std::uint8_t>> inputs;
  for (int t = 0; t < kThreads; ++t) {
    clients.push_back(std::make_unique<client::Client>(options));
    inputs.push_back(testing::RandomDescriptors(1000, 100 + t));
    for (int warm = 0; warm < 10; ++warm) clients.back()->Transform(inputs.back());
  }
  std::vector<double> all;
  double calls_per_s = 0;
  for (auto _ : state) {
    std::vector<std::vector<double>> millis(kThreads);
    const auto start = Clock::now();
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t) {
      threads.emplace_back([&, t] {
        millis[t].reserve(kCallsPerThread);
        for (int i = 0; i < kCallsPerThread; ++i) {
          const auto before = Clock::now();
          benchmark::DoNotOptimize(clients[t]->Transform(inputs[t]));
          millis[t].push_back(
              std::chrono::duration<double, std::milli>(Clock::now() - before).count());
        }
      });
    }
    for (std::thread& thread : threads) thread.join();
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    state.SetIterationTime(seconds);
    calls_per_s = kThreads * kCallsPerThread / seconds;
    for (const auto& one : millis) all.insert(all.end(), one.begin(), one.end());
  }
  std::sort(all.begin(), all.end());
  const auto at = [&](double q) { return all[static_cast<std::size_t>(q * (all.size() - 1))]; };
  state.counters["calls_per_s"] = calls_per_s;
  state.counters["p50_ms"] = at(0.50);
  state.counters["p99_ms"] = at(0.99);
}
BENCHMARK(BM_FleetTransform)
    ->ArgNames({"servers", "nginx"})
    ->Args({1, 0})
    ->Args({1, 1})
    ->Args({2, 0})
    ->Args({2, 1})
    ->Args({3, 0})
    ->Args({3, 1})
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
