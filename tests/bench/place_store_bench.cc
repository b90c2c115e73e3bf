// Place store costs at server scale, with real-sized entries (900 words over
// a 700k-word vocabulary, L1-normalised tf-idf-like values; geometry of 1000
// keypoints x 16 bytes and 1000 x 32 descriptor bytes), made with a fixed seed:
//  - group-commit add latency on a small store while a 100k-entry store of the
//    same StoreResources compacts, against none compacting (same run);
//  - start-up of a 100k-entry store from snapshot + log (wall time, RSS peak);
//  - memory per entry, with and without geometry, and what it is made of;
//  - threads and open files with 1000 idle and 1000 active durable stores.
// Files go to a folder under the temp directory, removed at exit.
#include <benchmark/benchmark.h>
#include <fcntl.h>
#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench_support.h"
#include "hbrb/place/place_store.h"
#include "random_bow.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr std::uint32_t kVocabularyWords = 700'000;
constexpr std::size_t kWordsPerEntry = 900;
constexpr std::size_t kKeypoints = 1000;
constexpr std::size_t kKeypointBytes = 16;  // x, y, angle, response (float each).
constexpr std::size_t kDescriptorBytes = 32;
constexpr std::uint32_t kVocabularyChecksum = 0x6b5a1c3du;
constexpr ScoringType kScoring = ScoringType::kL1;

// Big store layout: entries in the snapshot, then in the log.
constexpr std::size_t kBigSnapshotEntries = 90'000;
constexpr std::size_t kBigLogEntries = 10'000;

const fs::path& BenchDir() {
  static const fs::path dir = [] {
    fs::path path = fs::temp_directory_path() / ("hbrb-place-bench-" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
    return path;
  }();
  return dir;
}

// 900 distinct words, sorted, with tf-idf-like values (a small term count
// times an idf of 2..12) normalised to an L1 norm of 1.
BowVector MakeBow(std::mt19937_64& rng) {
  return testing::RandomBow(
      rng, {.words_per_vector = kWordsPerEntry, .vocabulary_words = kVocabularyWords});
}

std::string MakeGeometry(std::mt19937_64& rng) {
  std::string geometry(kKeypoints * (kKeypointBytes + kDescriptorBytes), '\0');
  std::uniform_real_distribution<float> x(0, 640), y(0, 480), angle(0, 360), response(0, 1e-3f);
  char* out = geometry.data();
  for (std::size_t i = 0; i < kKeypoints; ++i) {
    const float keypoint[4] = {x(rng), y(rng), angle(rng), response(rng)};
    std::memcpy(out, keypoint, sizeof keypoint);
    out += sizeof keypoint;
  }
  for (char* end = geometry.data() + geometry.size(); out < end; out += 8) {
    const std::uint64_t bits = rng();
    std::memcpy(out, &bits, 8);
  }
  return geometry;
}

EntryMetadata MakeMetadata(std::size_t frame) {
  return EntryMetadata{0.05 * static_cast<double>(frame), "frame-" + std::to_string(frame)};
}

struct PreparedEntry {
  BowVector bow;
  EntryMetadata metadata;
  std::string geometry;
};

std::vector<PreparedEntry> MakeEntries(std::size_t count, bool geometry, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<PreparedEntry> entries(count);
  for (std::size_t i = 0; i < count; ++i) {
    entries[i].bow = MakeBow(rng);
    entries[i].metadata = MakeMetadata(i);
    if (geometry) entries[i].geometry = MakeGeometry(rng);
  }
  return entries;
}

std::size_t CountDirEntries(const char* path) {
  std::size_t count = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(path)) ++count;
  return count;
}
std::size_t ThreadCount() { return CountDirEntries("/proc/self/task"); }
std::size_t OpenFileCount() { return CountDirEntries("/proc/self/fd"); }

// Lowers the RSS peak (VmHWM) to the current RSS; false when the kernel refuses.
bool ResetPeakRss() {
  std::ofstream clear_refs("/proc/self/clear_refs");
  clear_refs << "5";
  clear_refs.flush();
  return static_cast<bool>(clear_refs);
}

// Drops the page cache of a file's clean pages (a cold start without root).
void EvictFromPageCache(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  ::fdatasync(fd);
  ::posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
  ::close(fd);
}

double Percentile(std::vector<double> values, double fraction) {
  if (values.empty()) return 0;
  const std::size_t rank =
      std::min(values.size() - 1, static_cast<std::size_t>(fraction * (values.size() - 1) + 0.5));
  std::nth_element(values.begin(), values.begin() + rank, values.end());
  return values[rank];
}

// ---- 3. Memory per entry -----------------------------------------------------

void BM_MemoryPerEntry(benchmark::State& state) {
  const bool geometry = state.range(0) != 0;
  constexpr std::size_t kEntries = 20'000;
  std::size_t rss_growth = 0, posting_bytes = 0, bow_bytes = 0, geometry_bytes = 0;
  for (auto _ : state) {
    malloc_trim(0);
    const std::size_t rss_before = bench::CurrentRssBytes();
    auto store = std::make_unique<PlaceStore>(kVocabularyChecksum, kScoring);
    std::mt19937_64 rng(3);
    bow_bytes = geometry_bytes = 0;
    for (std::size_t i = 0; i < kEntries; ++i) {
      BowVector bow = MakeBow(rng);
      bow_bytes += bow.capacity() * sizeof(BowEntry);
      std::string bytes = geometry ? MakeGeometry(rng) : std::string();
      geometry_bytes += bytes.size();
      store->Add(std::move(bow), MakeMetadata(i), std::move(bytes));
    }
    rss_growth = bench::CurrentRssBytes() - rss_before;
    posting_bytes = store->index().posting_bytes();
    benchmark::DoNotOptimize(store->size());
    state.PauseTiming();
    store.reset();
    state.ResumeTiming();
  }
  const auto per_entry = [&](std::size_t bytes) {
    return static_cast<double>(bytes) / static_cast<double>(kEntries);
  };
  const double rss = per_entry(rss_growth);
  state.counters["rss_B_per_entry"] = rss;
  state.counters["postings_B_per_entry"] = per_entry(posting_bytes);
  state.counters["bow_B_per_entry"] = per_entry(bow_bytes);
  state.counters["geometry_B_per_entry"] = per_entry(geometry_bytes);
  // Entry records, metadata, the id map, allocator overhead.
  state.counters["other_B_per_entry"] =
      rss - per_entry(posting_bytes) - per_entry(bow_bytes) - per_entry(geometry_bytes);
  state.counters["words_per_entry"] = static_cast<double>(kWordsPerEntry);
  state.SetLabel(geometry ? "with geometry" : "without geometry");
}
BENCHMARK(BM_MemoryPerEntry)
    ->ArgName("geometry")
    ->Arg(0)
    ->Arg(1)
    ->Iterations(1)
    ->Repetitions(1)  // Same seed, same allocations: one run is the figure.
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---- The 100k-entry store, built once: 90k adds, a compaction, 10k adds (its
// snapshot holds 90k entries, its log 10k). ------------------------------------

const std::string kBigName = "big";

PlaceStoreOptions BigBuildOptions() {
  PlaceStoreOptions options;
  options.sync = SyncPolicy::kNone;
  options.compact_log_bytes = std::uint64_t{1} << 40;
  return options;
}

void BuildBigStore() {
  static std::once_flag built;
  std::call_once(built, [] {
    const auto start = Clock::now();
    auto resources = std::make_shared<StoreResources>();
    auto store = PlaceStore::Create(BenchDir().string(), kBigName, kVocabularyChecksum, kScoring,
                                    BigBuildOptions(), resources);
    std::mt19937_64 rng(1);
    for (std::size_t i = 0; i < kBigSnapshotEntries + kBigLogEntries; ++i) {
      if (i == kBigSnapshotEntries) store->Compact();
      store->Add(MakeBow(rng), MakeMetadata(i));
    }
    store->Close();
    store.reset();
    resources.reset();
    std::cerr << "built the " << kBigSnapshotEntries + kBigLogEntries << "-entry store in "
              << std::chrono::duration<double>(Clock::now() - start).count() << " s\n";
  });
}

// The last store the start-up benchmark opened (with the resources it shares),
// kept as the compacting store of the latency benchmark: a second Open of
// 100k entries would double the run time.
struct OpenedBigStore {
  std::shared_ptr<StoreResources> resources;
  std::shared_ptr<PlaceStore> store;
  CompactionOptions compaction;  // What `resources` was made with.
};
OpenedBigStore& RetainedBigStore() {
  static OpenedBigStore opened;
  return opened;
}

// ---- 2. Start-up -------------------------------------------------------------

void BM_OpenBigStore(benchmark::State& state) {
  const bool cold = state.range(0) != 0;
  BuildBigStore();
  const std::string dir = BenchDir().string();
  StoreRecovery recovery;
  double seconds = 0;
  std::size_t rss_growth = 0, peak_growth = 0, entries = 0;
  bool peak_reset = false;
  for (auto _ : state) {
    state.PauseTiming();
    RetainedBigStore() = {};
    auto resources = std::make_shared<StoreResources>();
    if (cold) {
      EvictFromPageCache(PlaceStore::SnapshotPath(dir, kBigName));
      EvictFromPageCache(PlaceStore::LogPath(dir, kBigName));
    }
    malloc_trim(0);
    peak_reset = ResetPeakRss();
    const std::size_t rss_before = bench::CurrentRssBytes();
    state.ResumeTiming();
    const auto start = Clock::now();
    auto store = PlaceStore::Open(dir, kBigName, {}, resources, &recovery);
    seconds = std::chrono::duration<double>(Clock::now() - start).count();
    state.PauseTiming();
    rss_growth = bench::CurrentRssBytes() - rss_before;
    peak_growth = bench::PeakRssBytes() - rss_before;
    entries = store->size();
    RetainedBigStore() = {std::move(resources), std::move(store), CompactionOptions{}};
    state.ResumeTiming();
  }
  state.counters["open_s"] = seconds;
  state.counters["entries"] = static_cast<double>(entries);
  state.counters["snapshot_entries"] = static_cast<double>(recovery.snapshot_entries);
  state.counters["replayed_adds"] = static_cast<double>(recovery.replayed_adds);
  state.counters["rss_growth_MB"] = static_cast<double>(rss_growth) / 1e6;
  // Only meaningful when the peak could be reset just before Open.
  state.counters["peak_rss_growth_MB"] = peak_reset ? static_cast<double>(peak_growth) / 1e6 : -1;
  state.SetLabel(cold ? "page cache dropped" : "page cache warm");
}
// Warm page cache only: with the cache dropped (cold:1, posix_fadvise) the
// time is the same, Open being bound by CPU; left out to keep the run short.
BENCHMARK(BM_OpenBigStore)
    ->ArgName("cold")
    ->Arg(0)
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---- 1. Add latency while another store of the same resources compacts -------

constexpr int kWriterThreads = 4;
constexpr double kPhaseSeconds = 3.0;

// Group-commit adds from kWriterThreads threads until `keep_going` is false;
// returns each add's latency in microseconds.
std::vector<double> TimedAdds(PlaceStore& store, const std::vector<PreparedEntry>& pool,
                              const std::function<bool()>& keep_going) {
  std::vector<std::vector<double>> per_thread(kWriterThreads);
  std::vector<std::thread> writers;
  for (int t = 0; t < kWriterThreads; ++t) {
    writers.emplace_back([&, t] {
      std::size_t next = static_cast<std::size_t>(t);
      while (keep_going()) {
        const PreparedEntry& entry = pool[next++ % pool.size()];
        BowVector bow = entry.bow;
        EntryMetadata metadata = entry.metadata;
        std::string geometry = entry.geometry;
        const auto start = Clock::now();
        store.Add(std::move(bow), std::move(metadata), std::move(geometry));
        per_thread[t].push_back(
            std::chrono::duration<double, std::micro>(Clock::now() - start).count());
      }
    });
  }
  for (std::thread& writer : writers) writer.join();
  std::vector<double> all;
  for (const auto& latencies : per_thread)
    all.insert(all.end(), latencies.begin(), latencies.end());
  return all;
}

void BM_AddLatencyDuringCompaction(benchmark::State& state) {
  BuildBigStore();
  const std::string dir = BenchDir().string();
  const std::vector<PreparedEntry> pool = MakeEntries(32, /*geometry=*/true, 5);
  std::mt19937_64 big_rng(7);
  std::vector<double> idle, compacting;
  std::size_t compactions = 0;
  double compaction_seconds = 0;
  CompactionOptions compaction;
  compaction.write_piece_bytes = static_cast<std::size_t>(state.range(0)) << 10;
  compaction.max_yield_ms = static_cast<std::uint32_t>(state.range(1));
  compaction.background_priority = state.range(2) != 0;
  compaction.max_bytes_per_second = static_cast<std::uint64_t>(state.range(3)) << 20;
  for (auto _ : state) {
    // As in a server: every store shares one StoreResources.
    OpenedBigStore& retained = RetainedBigStore();
    if (!retained.store || retained.compaction.write_piece_bytes != compaction.write_piece_bytes ||
        retained.compaction.max_yield_ms != compaction.max_yield_ms ||
        retained.compaction.background_priority != compaction.background_priority ||
        retained.compaction.max_bytes_per_second != compaction.max_bytes_per_second) {
      retained = {};
      auto resources = std::make_shared<StoreResources>(LogResourcesOptions{}, compaction);
      retained = {resources, PlaceStore::Open(dir, kBigName, {}, resources), compaction};
    }
    const std::shared_ptr<StoreResources> resources = RetainedBigStore().resources;
    PlaceStore* big = RetainedBigStore().store.get();
    const std::string small_name = "small";
    PlaceStoreOptions small_options;  // Group commit.
    // No background compaction of the small store in either phase.
    small_options.compact_log_bytes = std::uint64_t{1} << 40;
    auto small = PlaceStore::Create(dir, small_name, kVocabularyChecksum, kScoring, small_options,
                                    resources);

    const auto idle_end = Clock::now() + std::chrono::duration<double>(kPhaseSeconds);
    idle = TimedAdds(*small, pool, [&] { return Clock::now() < idle_end; });

    // Compacts (one add first, so that the log is not empty) until the phase
    // has lasted kPhaseSeconds, at least once; the adds run meanwhile.
    std::atomic<bool> compacting_now{true};
    std::string compaction_error;
    compactions = 0;
    std::thread compactor([&] {
      const auto start = Clock::now();
      do {
        // On the resources' compaction thread, as a server's compactions run.
        big->Add(MakeBow(big_rng), MakeMetadata(big->next_id()));
        big->CompactInBackground();
        resources->WaitIdle();
        if (!big->compaction_error().empty()) compaction_error = big->compaction_error();
        ++compactions;
      } while (Clock::now() - start < std::chrono::duration<double>(kPhaseSeconds));
      compaction_seconds =
          std::chrono::duration<double>(Clock::now() - start).count() / compactions;
      compacting_now = false;
    });
    compacting = TimedAdds(*small, pool, [&] { return compacting_now.load(); });
    compactor.join();
    if (!compaction_error.empty()) {
      state.SkipWithError(("compaction failed: " + compaction_error).c_str());
      return;
    }

    small->Close();
    small.reset();
    PlaceStore::Remove(dir, small_name);
  }
  const double idle_p99 = Percentile(idle, 0.99);
  const double compacting_p99 = Percentile(compacting, 0.99);
  state.counters["idle_p50_us"] = Percentile(idle, 0.50);
  state.counters["idle_p99_us"] = idle_p99;
  state.counters["compacting_p50_us"] = Percentile(compacting, 0.50);
  state.counters["compacting_p99_us"] = compacting_p99;
  state.counters["p99_ratio"] = idle_p99 > 0 ? compacting_p99 / idle_p99 : 0;
  state.counters["idle_adds"] = static_cast<double>(idle.size());
  state.counters["compacting_adds"] = static_cast<double>(compacting.size());
  state.counters["compactions"] = static_cast<double>(compactions);
  state.counters["compaction_s"] = compaction_seconds;
  state.SetLabel(std::to_string(kWriterThreads) +
                 " writers, 48 KB geometry per add; compaction at " +
                 RetainedBigStore().resources->priority());
}
BENCHMARK(BM_AddLatencyDuringCompaction)
    ->ArgNames({"piece_KiB", "yield_ms", "lowered", "MiB_per_s"})
    ->Args({1024, 0, 1, 64})  // The defaults.
    ->Args({1024, 0, 1, 0})   // No byte rate.
    ->Args({1024, 0, 0, 0})   // No byte rate, the compaction thread at the process's priority.
    ->Args({256, 20, 1, 0})   // No byte rate, smaller pieces, stepping aside for log syncs.
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---- 4. Threads and open files with 1000 stores --------------------------------

void BM_ThousandStores(benchmark::State& state) {
  constexpr std::size_t kStores = 1000;
  constexpr int kWriters = 8;
  const std::size_t max_open_files = static_cast<std::size_t>(state.range(0));
  const fs::path dir = BenchDir() / ("many-" + std::to_string(max_open_files));
  const std::vector<PreparedEntry> pool = MakeEntries(16, /*geometry=*/false, 11);
  std::size_t base_tasks = 0, base_fds = 0, idle_tasks = 0, idle_fds = 0;
  std::size_t active_tasks = 0, active_fds = 0, after_tasks = 0, after_fds = 0, open_logs = 0;
  std::size_t effective_cap = 0;
  double create_seconds = 0, write_seconds = 0;
  for (auto _ : state) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    base_tasks = ThreadCount();
    base_fds = OpenFileCount();
    LogResourcesOptions log_options;
    log_options.max_open_files = max_open_files;
    auto resources = std::make_shared<StoreResources>(log_options);
    effective_cap = resources->logs()->options().max_open_files;
    // Created from kWriters threads at once (each Create waits for its files'
    // fsyncs), as a server's concurrent calls would.
    const auto create_start = Clock::now();
    std::vector<std::shared_ptr<PlaceStore>> stores(kStores);
    std::vector<std::thread> creators;
    for (int t = 0; t < kWriters; ++t) {
      creators.emplace_back([&, t] {
        for (std::size_t i = static_cast<std::size_t>(t); i < kStores; i += kWriters) {
          stores[i] = PlaceStore::Create(dir.string(), "db-" + std::to_string(i),
                                         kVocabularyChecksum, kScoring, {}, resources);
        }
      });
    }
    for (std::thread& creator : creators) creator.join();
    create_seconds = std::chrono::duration<double>(Clock::now() - create_start).count();
    idle_tasks = ThreadCount();
    idle_fds = OpenFileCount();

    // Every store gets one add, from kWriters threads at once; the peak counts
    // are sampled meanwhile.
    std::atomic<bool> writing{true};
    std::atomic<std::size_t> peak_tasks{0}, peak_fds{0};
    std::thread sampler([&] {
      while (writing) {
        peak_tasks = std::max(peak_tasks.load(), ThreadCount());
        peak_fds = std::max(peak_fds.load(), OpenFileCount());
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    });
    const auto write_start = Clock::now();
    std::vector<std::thread> writers;
    for (int t = 0; t < kWriters; ++t) {
      writers.emplace_back([&, t] {
        for (std::size_t i = static_cast<std::size_t>(t); i < kStores; i += kWriters) {
          const PreparedEntry& entry = pool[i % pool.size()];
          stores[i]->Add(entry.bow, entry.metadata);
        }
      });
    }
    for (std::thread& writer : writers) writer.join();
    write_seconds = std::chrono::duration<double>(Clock::now() - write_start).count();
    writing = false;
    sampler.join();
    // The sampler and writers themselves are not the stores' threads.
    active_tasks = peak_tasks - 1 - kWriters;
    active_fds = peak_fds;
    after_tasks = ThreadCount();
    after_fds = OpenFileCount();
    open_logs = resources->logs()->open_files();

    for (const auto& store : stores) store->Close();
    stores.clear();
    resources.reset();
    fs::remove_all(dir);
  }
  // The directory iteration itself holds one descriptor in each count.
  state.counters["baseline_threads"] = static_cast<double>(base_tasks);
  state.counters["baseline_fds"] = static_cast<double>(base_fds);
  state.counters["idle_threads"] = static_cast<double>(idle_tasks);
  state.counters["idle_fds"] = static_cast<double>(idle_fds);
  state.counters["active_peak_threads"] = static_cast<double>(active_tasks);
  state.counters["active_peak_fds"] = static_cast<double>(active_fds);
  state.counters["after_threads"] = static_cast<double>(after_tasks);
  state.counters["after_fds"] = static_cast<double>(after_fds);
  state.counters["open_logs"] = static_cast<double>(open_logs);
  state.counters["max_open_files"] = static_cast<double>(effective_cap);
  state.counters["create_s"] = create_seconds;
  state.counters["write_s"] = write_seconds;
}
BENCHMARK(BM_ThousandStores)
    ->ArgName("max_open_files")
    ->Arg(0)  // The default cap, as a server runs; a lower one (e.g. 128) bounds the descriptors.
    ->Iterations(1)
    ->Repetitions(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace hbrb

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  hbrb::RetainedBigStore() = {};
  std::filesystem::remove_all(hbrb::BenchDir());
  return 0;
}
