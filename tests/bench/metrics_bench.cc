// What observability costs: an Info call over loopback to an in-process
// server with the access log off (the baseline) and on (formatted into a
// sink that discards it, so the figure is the interceptor and the formatting,
// not a terminal), the call counters alone (one and two threads), and one
// rendering of /metrics with 1000 place databases.
//
// Run: metrics_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>
#include <grpcpp/grpcpp.h>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>
#include <string>

#include "hbrb/server/metrics.h"
#include "hbrb/server/server.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "test_support.h"

namespace hbrb {
namespace {

std::unique_ptr<server::Server> StartServer(bool access_log, VocabularyPtr vocabulary) {
  server::ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.access_log = access_log;
  auto server = std::make_unique<server::Server>(
      server::MakeServedVocabulary(std::move(vocabulary), VocabularyFormat::kNative, "bench"),
      options, server::TrainerFunction{});
  server->Start();
  return server;
}

void BM_InfoCall(benchmark::State& state) {
  const bool access_log = state.range(0) != 0;
  auto previous = spdlog::default_logger();
  auto discard =
      std::make_shared<spdlog::logger>("discard", std::make_shared<spdlog::sinks::null_sink_mt>());
  discard->set_level(spdlog::level::info);
  spdlog::set_default_logger(discard);
  {
    auto server =
        StartServer(access_log, Vocabulary::FromSpec(testing::FullTreeSpec(4, 3, 1), "bench tree"));
    auto stub = v1::VocabularyService::NewStub(grpc::CreateChannel(
        "127.0.0.1:" + std::to_string(server->port()), grpc::InsecureChannelCredentials()));
    for (auto _ : state) {
      grpc::ClientContext context;
      v1::InfoResponse response;
      if (!stub->Info(&context, v1::InfoRequest(), &response).ok()) {
        state.SkipWithError("Info failed");
        break;
      }
      benchmark::DoNotOptimize(response);
    }
    server->Shutdown();
  }
  spdlog::set_default_logger(previous);
  state.SetLabel(access_log ? "access log on" : "access log off");
}
BENCHMARK(BM_InfoCall)->ArgName("access_log")->Arg(0)->Arg(1)->UseRealTime();

server::CallCounters& SharedCounters() {
  static auto* counters = new server::CallCounters();
  return *counters;
}

void BM_CallCountersRecord(benchmark::State& state) {
  server::CallCounters& counters = SharedCounters();
  std::uint64_t nanos = 1000;
  for (auto _ : state) {
    counters.Record("Transform", grpc::StatusCode::OK, nanos);
    nanos = nanos * 3 % 1000003;
  }
}
BENCHMARK(BM_CallCountersRecord)->Threads(1)->Threads(2)->UseRealTime();

void BM_RenderMetrics(benchmark::State& state) {
  const auto databases = static_cast<std::size_t>(state.range(0));
  VocabularyPtr vocabulary = Vocabulary::FromSpec(testing::FullTreeSpec(4, 3, 1), "bench tree");
  server::ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.access_log = false;
  options.max_databases = databases + 1;
  server::Server server(
      server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "bench"), options,
      server::TrainerFunction{});
  server.Start();
  for (std::size_t i = 0; i < databases; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "db-%05zu", i);
    server.databases().Create(name, vocabulary->checksum(), vocabulary->scoring());
  }
  std::size_t bytes = 0;
  for (auto _ : state) {
    const std::string text = server.RenderMetrics();
    bytes = text.size();
    benchmark::DoNotOptimize(text.data());
  }
  state.counters["bytes"] = static_cast<double>(bytes);
  server.Shutdown();
}
BENCHMARK(BM_RenderMetrics)->ArgName("databases")->Arg(10)->Arg(1000);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
