// The place index's posting lists, compact (delta-coded ids, 16-bit weights,
// hbrb/place/place_index.h) against the 12-byte postings it replaced
// (BaselinePlaceIndex, tests/place/baseline_place_index.h), in one run, on
// real-sized synthetic entries (900 words over a 700k-word vocabulary,
// L1-normalised tf-idf-like values, as place_store_bench):
//  - index bytes per entry at 100k entries, as adds fill the index and as
//    start-up's batch loads it, counted by the structures and as RSS growth;
//  - memory per entry of the entries and the index together, with and
//    without 48 KB of frame geometry (20k entries);
//  - Query p50 and p99 on 100k entries (L1, 10 results), for queries that
//    revisit a stored place and for unrelated ones, each layout on its own
//    and both on every query back to back (the fairer ratio on a busy
//    machine).
// Run: place_index_bench --benchmark_repetitions=3
#include <benchmark/benchmark.h>
#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "baseline_place_index.h"
#include "bench_support.h"
#include "hbrb/core/scoring.h"
#include "hbrb/place/place_index.h"
#include "random_bow.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;

constexpr std::uint32_t kVocabularyWords = 700'000;
constexpr std::size_t kWordsPerEntry = 900;
constexpr std::size_t kEntries = 100'000;
constexpr std::size_t kGeometryEntries = 20'000;
constexpr std::size_t kGeometryBytes = 1000 * (16 + 32);  // Keypoints and descriptors.
constexpr ScoringType kScoring = ScoringType::kL1;

// 900 distinct words, sorted, a small term count times an idf of 2..12,
// normalised to an L1 norm of 1.
BowVector MakeBow(std::mt19937_64& rng) {
  return testing::RandomBow(rng, {.words_per_vector = kWordsPerEntry,
                                  .vocabulary_words = kVocabularyWords,
                                  .scoring = kScoring});
}

// A revisit of `place`: three quarters of its words kept (values jittered),
// the rest replaced by other words.
BowVector Revisit(const BowVector& place, std::mt19937_64& rng) {
  std::uniform_int_distribution<WordId> word(0, kVocabularyWords - 1);
  std::uniform_real_distribution<double> jitter(0.7, 1.3);
  BowVector bow;
  for (const BowEntry& entry : place) {
    if (rng() % 4 != 0) bow.push_back({entry.word, entry.value * jitter(rng)});
  }
  const BowVector fresh = MakeBow(rng);
  for (std::size_t i = 0; bow.size() < place.size() && i < fresh.size(); ++i) {
    bow.push_back(fresh[i]);
  }
  std::sort(bow.begin(), bow.end(),
            [](const BowEntry& a, const BowEntry& b) { return a.word < b.word; });
  bow.erase(std::unique(bow.begin(), bow.end(),
                        [](const BowEntry& a, const BowEntry& b) { return a.word == b.word; }),
            bow.end());
  NormalizeForScoring(&bow, kScoring);
  return bow;
}

std::vector<std::pair<EntryId, PlaceEntryPtr>> MakeEntries(std::size_t count, bool geometry,
                                                           std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::pair<EntryId, PlaceEntryPtr>> entries;
  entries.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    auto entry = std::make_shared<PlaceEntry>();
    entry->bow = MakeBow(rng);
    entry->metadata = {0.05 * static_cast<double>(i), "frame-" + std::to_string(i)};
    if (geometry) {
      entry->geometry.resize(kGeometryBytes);
      for (std::size_t b = 0; b < kGeometryBytes; b += 8) {
        const std::uint64_t bits = rng();
        std::memcpy(entry->geometry.data() + b, &bits, 8);
      }
    }
    entries.emplace_back(i, std::move(entry));
  }
  return entries;
}

// The 100k entries, shared by every index below (made once).
const std::vector<std::pair<EntryId, PlaceEntryPtr>>& Entries() {
  static const auto entries = MakeEntries(kEntries, false, 1);
  return entries;
}

enum Layout { kBaseline = 0, kCompact = 1 };
const char* LayoutName(int layout) { return layout == kBaseline ? "baseline" : "compact"; }

// One index of either layout.
struct AnyIndex {
  std::unique_ptr<BaselinePlaceIndex> baseline;
  std::unique_ptr<PlaceIndex> compact;

  explicit AnyIndex(int layout) {
    if (layout == kBaseline) {
      baseline = std::make_unique<BaselinePlaceIndex>(kScoring);
    } else {
      compact = std::make_unique<PlaceIndex>(1, kScoring);
    }
  }
  void Insert(EntryId id, PlaceEntryPtr entry) {
    baseline ? baseline->Insert(id, std::move(entry)) : compact->Insert(id, std::move(entry));
  }
  void InsertBatch(std::vector<std::pair<EntryId, PlaceEntryPtr>> entries) {
    baseline ? baseline->InsertBatch(std::move(entries)) : compact->InsertBatch(std::move(entries));
  }
  std::vector<DatabaseQueryResult> Query(const BowVector& query,
                                         const DatabaseQueryOptions& options) const {
    return baseline ? baseline->Query(query, options) : compact->Query(query, options);
  }
  std::size_t posting_bytes() const {
    return baseline ? baseline->posting_bytes() : compact->posting_bytes();
  }
};

// What building an index cost.
struct Built {
  std::unique_ptr<AnyIndex> index;
  std::size_t posting_bytes = 0;
  std::size_t rss_growth = 0;
  double seconds = 0;
};

Built Build(int layout, bool batch, const std::vector<std::pair<EntryId, PlaceEntryPtr>>& entries) {
  malloc_trim(0);
  Built built;
  const std::size_t rss_before = bench::CurrentRssBytes();
  const auto start = Clock::now();
  built.index = std::make_unique<AnyIndex>(layout);
  if (batch) {
    built.index->InsertBatch(entries);
  } else {
    for (const auto& [id, entry] : entries) built.index->Insert(id, entry);
  }
  built.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  built.rss_growth = bench::CurrentRssBytes() - rss_before;
  built.posting_bytes = built.index->posting_bytes();
  return built;
}

double PerEntry(std::size_t bytes, std::size_t entries) {
  return static_cast<double>(bytes) / static_cast<double>(entries);
}

// ---- Index bytes per entry at 100k entries -------------------------------------

void BM_IndexMemory(benchmark::State& state) {
  const int layout = static_cast<int>(state.range(0));
  const bool batch = state.range(1) != 0;
  const auto& entries = Entries();
  Built built;
  for (auto _ : state) {
    built = Build(layout, batch, entries);
    state.PauseTiming();
    built.index.reset();
    state.ResumeTiming();
  }
  state.counters["index_B_per_entry"] = PerEntry(built.posting_bytes, entries.size());
  state.counters["index_rss_B_per_entry"] = PerEntry(built.rss_growth, entries.size());
  state.counters["index_B_per_word"] =
      PerEntry(built.posting_bytes, entries.size() * kWordsPerEntry);
  state.counters["build_s"] = built.seconds;
  state.SetLabel(std::string(LayoutName(layout)) + (batch ? ", batch load" : ", adds"));
}
BENCHMARK(BM_IndexMemory)
    ->ArgNames({"compact", "batch"})
    ->Args({kBaseline, 0})
    ->Args({kCompact, 0})
    ->Args({kBaseline, 1})
    ->Args({kCompact, 1})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---- Memory per entry, entries and index together ---------------------------------

void BM_EntryMemory(benchmark::State& state) {
  const int layout = static_cast<int>(state.range(0));
  const bool geometry = state.range(1) != 0;
  std::size_t rss_growth = 0, posting_bytes = 0, bow_bytes = 0, geometry_bytes = 0;
  for (auto _ : state) {
    malloc_trim(0);
    const std::size_t rss_before = bench::CurrentRssBytes();
    {
      auto entries = MakeEntries(kGeometryEntries, geometry, 3);
      bow_bytes = geometry_bytes = 0;
      for (const auto& [id, entry] : entries) {
        bow_bytes += entry->bow.capacity() * sizeof(BowEntry);
        geometry_bytes += entry->geometry.size();
      }
      AnyIndex index(layout);
      for (auto& [id, entry] : entries) index.Insert(id, std::move(entry));
      rss_growth = bench::CurrentRssBytes() - rss_before;
      posting_bytes = index.posting_bytes();
      state.PauseTiming();
    }
    state.ResumeTiming();
  }
  const double rss = PerEntry(rss_growth, kGeometryEntries);
  state.counters["rss_B_per_entry"] = rss;
  state.counters["index_B_per_entry"] = PerEntry(posting_bytes, kGeometryEntries);
  state.counters["bow_B_per_entry"] = PerEntry(bow_bytes, kGeometryEntries);
  state.counters["geometry_B_per_entry"] = PerEntry(geometry_bytes, kGeometryEntries);
  // Entry records, metadata, the id map, allocator overhead.
  state.counters["other_B_per_entry"] = rss - PerEntry(posting_bytes, kGeometryEntries) -
                                        PerEntry(bow_bytes, kGeometryEntries) -
                                        PerEntry(geometry_bytes, kGeometryEntries);
  state.SetLabel(std::string(LayoutName(layout)) +
                 (geometry ? ", 48 KB geometry" : ", no geometry"));
}
BENCHMARK(BM_EntryMemory)
    ->ArgNames({"compact", "geometry"})
    ->Args({kBaseline, 0})
    ->Args({kCompact, 0})
    ->Args({kBaseline, 1})
    ->Args({kCompact, 1})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// ---- Query on 100k entries ----------------------------------------------------------

// Both indexes, filled by adds, kept for the query benchmarks.
AnyIndex& QueryIndex(int layout) {
  static std::unique_ptr<AnyIndex> indexes[2];
  if (!indexes[layout]) indexes[layout] = Build(layout, false, Entries()).index;
  return *indexes[layout];
}

// 64 queries: revisits of stored entries, or unrelated vectors.
const std::vector<BowVector>& Queries(bool revisits) {
  static const std::vector<std::vector<BowVector>> sets = [] {
    std::mt19937_64 rng(9);
    std::vector<std::vector<BowVector>> made(2);
    for (int i = 0; i < 64; ++i) {
      made[0].push_back(MakeBow(rng));
      made[1].push_back(Revisit(Entries()[rng() % Entries().size()].second->bow, rng));
    }
    return made;
  }();
  return sets[revisits ? 1 : 0];
}

double Percentile(std::vector<double> values, double fraction) {
  if (values.empty()) return 0;
  const std::size_t rank =
      std::min(values.size() - 1, static_cast<std::size_t>(fraction * (values.size() - 1) + 0.5));
  std::nth_element(values.begin(), values.begin() + rank, values.end());
  return values[rank];
}

void BM_Query100k(benchmark::State& state) {
  const int layout = static_cast<int>(state.range(0));
  const bool revisits = state.range(1) != 0;
  const AnyIndex& index = QueryIndex(layout);
  const std::vector<BowVector>& queries = Queries(revisits);
  DatabaseQueryOptions options;  // 10 results, as the server's default.
  std::vector<double> latencies;
  std::size_t next = 0, found_place = 0;
  for (auto _ : state) {
    const BowVector& query = queries[next++ % queries.size()];
    const auto start = Clock::now();
    const auto results = index.Query(query, options);
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    state.SetIterationTime(seconds);
    latencies.push_back(seconds * 1e6);
    found_place += !results.empty() && results[0].score > 0.3;
    benchmark::DoNotOptimize(results.data());
  }
  state.counters["p50_us"] = Percentile(latencies, 0.5);
  state.counters["p99_us"] = Percentile(latencies, 0.99);
  state.counters["top_above_0.3"] =
      static_cast<double>(found_place) / static_cast<double>(latencies.size());
  state.SetLabel(std::string(LayoutName(layout)) + (revisits ? ", revisits" : ", unrelated"));
}
BENCHMARK(BM_Query100k)
    ->ArgNames({"compact", "revisit"})
    ->Args({kBaseline, 1})
    ->Args({kCompact, 1})
    ->Args({kBaseline, 0})
    ->Args({kCompact, 0})
    ->Iterations(192)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);

// Both layouts on the same query back to back (in alternating order), so that
// the machine's load drifts alike for both: p50 of each and of the ratio.
void BM_Query100kPaired(benchmark::State& state) {
  const bool revisits = state.range(0) != 0;
  const AnyIndex& baseline = QueryIndex(kBaseline);
  const AnyIndex& compact = QueryIndex(kCompact);
  const std::vector<BowVector>& queries = Queries(revisits);
  DatabaseQueryOptions options;
  std::vector<double> baseline_us, compact_us, ratios;
  std::size_t next = 0;
  auto timed = [&](const AnyIndex& index, const BowVector& query) {
    const auto start = Clock::now();
    const auto results = index.Query(query, options);
    benchmark::DoNotOptimize(results.data());
    return std::chrono::duration<double, std::micro>(Clock::now() - start).count();
  };
  for (auto _ : state) {
    const BowVector& query = queries[next % queries.size()];
    double b, c;
    if (next++ % 2 == 0) {
      b = timed(baseline, query);
      c = timed(compact, query);
    } else {
      c = timed(compact, query);
      b = timed(baseline, query);
    }
    state.SetIterationTime((b + c) * 1e-6);
    baseline_us.push_back(b);
    compact_us.push_back(c);
    ratios.push_back(c / b);
  }
  state.counters["baseline_p50_us"] = Percentile(baseline_us, 0.5);
  state.counters["compact_p50_us"] = Percentile(compact_us, 0.5);
  state.counters["p50_ratio"] = Percentile(compact_us, 0.5) / Percentile(baseline_us, 0.5);
  state.counters["median_pair_ratio"] = Percentile(ratios, 0.5);
  state.counters["baseline_p99_us"] = Percentile(baseline_us, 0.99);
  state.counters["compact_p99_us"] = Percentile(compact_us, 0.99);
  state.SetLabel(revisits ? "revisits" : "unrelated");
}
BENCHMARK(BM_Query100kPaired)
    ->ArgName("revisit")
    ->Arg(1)
    ->Arg(0)
    ->Iterations(256)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
