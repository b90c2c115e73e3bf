// Vocabulary core: transform, load, parse, score and memory on a full
// k=10, L=6 tree (1,111,110 nodes, 10^6 words; synthetic descriptors).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>

#include "bench_support.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb {
namespace {

const TreeSpec& FullSpec() {
  static const TreeSpec spec = testing::FullTreeSpec(10, 6, 2024);
  return spec;
}

const VocabularyPtr& FullTree() {
  static const VocabularyPtr vocabulary = Vocabulary::FromSpec(FullSpec(), "full k10 L6");
  return vocabulary;
}

void BM_Transform1000(benchmark::State& state) {
  const auto level = static_cast<SimdLevel>(state.range(0));
  if (!CpuSupports(level)) {
    state.SkipWithError("CPU lacks this SIMD level");
    return;
  }
  const VocabularyPtr& vocabulary = FullTree();
  // A fresh set of descriptors per iteration would measure the generator;
  // rotating through 64 sets keeps the tree, not the input, in the caches.
  std::vector<std::vector<std::uint8_t>> inputs;
  for (int i = 0; i < 64; ++i) inputs.push_back(testing::RandomDescriptors(1000, 100 + i));
  BowVector bow;
  FeatureVector fv;
  std::size_t next = 0;
  const bool with_fv = state.range(1) != 0;
  for (auto _ : state) {
    const auto& input = inputs[next++ % inputs.size()];
    vocabulary->Transform(input.data(), 1000, &bow, with_fv ? &fv : nullptr, 4, level);
    benchmark::DoNotOptimize(bow.data());
  }
  state.SetLabel(SimdLevelName(level));
  state.SetItemsProcessed(state.iterations() * 1000);
}
BENCHMARK(BM_Transform1000)
    ->ArgNames({"simd", "fv"})
    ->Args({0, 0})
    ->Args({1, 0})
    ->Args({2, 0})
    ->Args({2, 1})
    ->Unit(benchmark::kMicrosecond);

std::filesystem::path TempFile(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("hbrb-bench-" + name);
}

void BM_LoadNative(benchmark::State& state) {
  const std::filesystem::path path = TempFile("full.hbrb");
  SaveVocabulary(*FullTree(), path.string(), VocabularyFormat::kNative);
  for (auto _ : state) {
    LoadedVocabulary loaded = LoadVocabulary(path.string());
    benchmark::DoNotOptimize(loaded.vocabulary.get());
  }
  std::filesystem::remove(path);
}
BENCHMARK(BM_LoadNative)->Unit(benchmark::kMillisecond);

void BM_ParseOrbSlamText(benchmark::State& state) {
  const std::string text = WriteOrbSlamText(*FullTree());
  for (auto _ : state) {
    VocabularyPtr vocabulary =
        Vocabulary::FromSpec(ReadOrbSlamText(text, "ORBvoc.txt"), "ORBvoc.txt");
    benchmark::DoNotOptimize(vocabulary.get());
  }
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(text.size()));
}
BENCHMARK(BM_ParseOrbSlamText)->Unit(benchmark::kMillisecond)->Iterations(3);

void BM_LoadOrbSlamBinary(benchmark::State& state) {
  const std::filesystem::path path = TempFile("full.bin");
  SaveVocabulary(*FullTree(), path.string(), VocabularyFormat::kOrbSlamBinary);
  for (auto _ : state) {
    LoadedVocabulary loaded = LoadVocabulary(path.string());
    benchmark::DoNotOptimize(loaded.vocabulary.get());
  }
  std::filesystem::remove(path);
}
BENCHMARK(BM_LoadOrbSlamBinary)->Unit(benchmark::kMillisecond)->Iterations(3);

// Two vectors of 1000 words each drawn from 10^6, about a third shared.
void BM_Score1000(benchmark::State& state) {
  const auto type = static_cast<ScoringType>(state.range(0));
  std::mt19937 rng(7);
  auto make = [&](std::uint32_t offset) {
    std::vector<WordId> words;
    for (int i = 0; i < 1000; ++i) words.push_back((i % 3 == 0 ? 0 : offset) + i * 997);
    std::sort(words.begin(), words.end());
    BowVector v;
    for (WordId w : words) v.push_back({w, 1.0 + rng() % 100});
    NormalizeForScoring(&v, type);
    return v;
  };
  const BowVector a = make(0), b = make(13);
  for (auto _ : state) benchmark::DoNotOptimize(Score(a, b, type));
  state.SetLabel(ScoringName(type));
}
BENCHMARK(BM_Score1000)->DenseRange(0, 5)->Unit(benchmark::kNanosecond);

// Resident memory of a loaded full tree: RSS growth over one native load.
void BM_ResidentMemory(benchmark::State& state) {
  const std::filesystem::path path = TempFile("rss.hbrb");
  SaveVocabulary(*FullTree(), path.string(), VocabularyFormat::kNative);
  double rss_mb = 0, tree_mb = 0;
  for (auto _ : state) {
    const std::size_t before = bench::CurrentRssBytes();
    LoadedVocabulary loaded = LoadVocabulary(path.string());
    const std::size_t after = bench::CurrentRssBytes();
    rss_mb = static_cast<double>(after - before) / 1e6;
    tree_mb = static_cast<double>(loaded.vocabulary->memory_bytes()) / 1e6;
  }
  state.counters["rss_growth_MB"] = rss_mb;
  state.counters["tree_MB"] = tree_mb;
  std::filesystem::remove(path);
}
BENCHMARK(BM_ResidentMemory)->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
