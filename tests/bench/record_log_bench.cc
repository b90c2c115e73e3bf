// Write-ahead log append rates: one fdatasync per record, and group commit
// with concurrent appenders (the durable database's two sync policies).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/place/record_log.h"

namespace hbrb {
namespace {

// A record the size of a database add of a 1000-feature image (~800 words).
const std::string& AddRecord() {
  static const std::string record(800 * 12 + 32, 'r');
  return record;
}

void BM_AppendDurable(benchmark::State& state) {
  const auto policy = static_cast<SyncPolicy>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const std::string path =
      (std::filesystem::temp_directory_path() / ("hbrb-bench-wal-" + std::to_string(::getpid())))
          .string();
  std::filesystem::remove(path);
  RecordLogOptions options;
  options.sync = policy;
  auto log = RecordLog::Open(
      path, options, [](std::string_view) {}, nullptr);
  constexpr int kPerThread = 200;
  for (auto _ : state) {
    std::vector<std::thread> workers;
    for (int t = 0; t < threads; ++t) {
      workers.emplace_back([&] {
        for (int i = 0; i < kPerThread; ++i) log->AppendDurable(AddRecord());
      });
    }
    for (std::thread& worker : workers) worker.join();
  }
  state.SetItemsProcessed(state.iterations() * threads * kPerThread);
  state.SetLabel(policy == SyncPolicy::kEveryWrite ? "every-write" : "group-commit");
  log.reset();
  std::filesystem::remove(path);
}
BENCHMARK(BM_AppendDurable)
    ->ArgNames({"policy", "threads"})
    ->Args({static_cast<int>(SyncPolicy::kEveryWrite), 1})
    ->Args({static_cast<int>(SyncPolicy::kGroupCommit), 1})
    ->Args({static_cast<int>(SyncPolicy::kGroupCommit), 16})
    ->Args({static_cast<int>(SyncPolicy::kGroupCommit), 64})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(3);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
