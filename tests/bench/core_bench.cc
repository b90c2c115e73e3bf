// Vocabulary core: transform, load, parse, score and memory on a full
// k=10, L=6 tree (1,111,110 nodes, 10^6 words; synthetic descriptors), and
// transform on a real trained k=10, L=6 tree with real descriptors beside a
// limit model measured in the same run (BM_RealTree*, BM_PointerChase):
//  - BM_PointerChase/chains:c: c independent dependent-load chains through a
//    random cyclic permutation of cache lines over a buffer as large as the
//    real tree; ns_per_load is the time per load, so chains:1 is the latency
//    of a random access at the tree's footprint and the smallest ns_per_load
//    over c the best the machine does with c misses in flight.
//  - BM_RealTreeTransform1000/fv:f/warm:w: Transform of 1000 held-out
//    descriptors (eval/ images) on the tree trained on all of train/
//    (k-majority, cached in the temp folder). warm:1 repeats 100 descriptors
//    whose paths then stay in L2: the compute floor. The model counter is
//    lines_below_l2 x the best ns_per_load + the floor; cold_lines the cache
//    lines one descriptor's descent touches below the levels that fit in L2.
//    sections:1 descends over the native file's sections instead of the
//    descent records: the baseline kernel, in the same run.
//  - BM_RealTreeTransformBatch/threads:t: t threads each transforming 8
//    images of 1000 descriptors per TransformBatch call.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <numeric>
#include <random>
#include <string>

#include "bench_support.h"
#include "hbrb/core/kernels.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/util/error.h"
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
  const Descent descent = state.range(2) != 0 ? Descent::kSections : Descent::kRecords;
  for (auto _ : state) {
    const auto& input = inputs[next++ % inputs.size()];
    vocabulary->Transform(input.data(), 1000, &bow, with_fv ? &fv : nullptr, 4, level, descent);
    benchmark::DoNotOptimize(bow.data());
  }
  state.SetLabel(std::string(SimdLevelName(level)) +
                 (descent == Descent::kSections ? " sections (baseline)" : " records"));
  state.SetItemsProcessed(state.iterations() * 1000);
}
BENCHMARK(BM_Transform1000)
    ->ArgNames({"simd", "fv", "sections"})
    ->Args({0, 0, 0})
    ->Args({1, 0, 0})
    ->Args({2, 0, 0})
    ->Args({2, 0, 1})
    ->Args({2, 1, 0})
    ->Args({2, 1, 1})
    ->Unit(benchmark::kMicrosecond);

// One nearest-child search among 10 children held in L1, per kernel:
// kernel:0 scalar, 1 AVX2, 2 AVX-512, 3 the baseline's AVX-512 (two children
// per register), 4 the baseline's AVX2 (one child at a time). 4096 queries
// over 64 blocks, each search independent.
void BM_NearestOf10(benchmark::State& state) {
  const int which = static_cast<int>(state.range(0));
  const SimdLevel level = which == 0                 ? SimdLevel::kScalar
                          : which == 1 || which == 4 ? SimdLevel::kAvx2
                                                     : SimdLevel::kAvx512;
  if (!CpuSupports(level)) {
    state.SkipWithError("CPU lacks this SIMD level");
    return;
  }
  const kernels::NearestFn nearest = which == 3   ? kernels::NearestAvx512ByPairs
                                     : which == 4 ? kernels::NearestAvx2ByChild
                                                  : kernels::KernelsFor(level).nearest;
  const std::vector<std::uint8_t> blocks = testing::RandomDescriptors(64 * 10, 7);
  const std::vector<std::uint8_t> queries = testing::RandomDescriptors(4096, 8);
  for (auto _ : state) {
    std::uint32_t sum = 0;
    for (std::size_t i = 0; i < 4096; ++i) {
      sum += nearest(queries.data() + 32 * i, blocks.data() + 320 * (i % 64), 10);
    }
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * 4096));
  state.SetLabel(which == 3   ? "avx512 by pairs (baseline)"
                 : which == 4 ? "avx2 by child (baseline)"
                              : SimdLevelName(level));
}
BENCHMARK(BM_NearestOf10)->ArgName("kernel")->DenseRange(0, 4)->Unit(benchmark::kMicrosecond);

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

// ---------------------------------------------------------------------------
// A real trained tree and real descriptors.

// The k=10, L=6 tree trained by k-majority on all of train/, cached as a
// native file in the temp folder (training descriptors from the file
// train_bench caches, else extracted). Null without the shared data.
const VocabularyPtr& RealTree() {
  static const VocabularyPtr tree = []() -> VocabularyPtr {
    const std::filesystem::path cached = TempFile("real-k10L6-kmajority.hbrb");
    try {
      return LoadVocabulary(cached.string()).vocabulary;
    } catch (const Error&) {
    }
    const std::filesystem::path folder = testing::DataPath("train");
    if (folder.empty()) return nullptr;
    TrainingSet set;
    try {
      set = ReadDescriptorFile(
          (std::filesystem::temp_directory_path() / "hbrb-bench-train-train-0.desc").string());
    } catch (const Error&) {
      set = ExtractTrainingSet(ListImages({folder.string()}), OrbOptions(), 2, nullptr);
    }
    TrainOptions options;
    options.clusterer = Clusterer::kKMajority;
    options.threads = 2;
    options.record_training_words = false;
    VocabularyPtr trained = TrainVocabulary(std::move(set), options).vocabulary;
    SaveVocabulary(*trained, cached.string(), VocabularyFormat::kNative);
    return trained;
  }();
  return tree;
}

// The held-out descriptors: every eval/ image's ORB descriptors.
const std::vector<std::uint8_t>* HeldOutDescriptors() {
  static const std::vector<std::uint8_t>* descriptors = []() -> std::vector<std::uint8_t>* {
    const std::filesystem::path folder = testing::DataPath("eval");
    if (folder.empty()) return nullptr;
    TrainingSet set = ExtractTrainingSet(ListImages({folder.string()}), OrbOptions(), 2, nullptr);
    return new std::vector<std::uint8_t>(std::move(set.descriptors));
  }();
  return descriptors;
}

// Cache lines one descent touches below the levels that fit in L2, averaged
// over the held-out descriptors. Per level below them, for a node of c
// children: over the records, the c descriptors and the table (ceil(c / 2)
// + ceil((4 + 5c) / 64) lines); over the sections, the c descriptors, one
// refs line and the next block record (ceil(c / 2) + 2 lines).
double ColdLinesPerDescriptor(const Vocabulary& vocabulary,
                              const std::vector<std::uint8_t>& descriptors, Descent descent) {
  const long l2 = sysconf(_SC_LEVEL2_CACHE_SIZE) > 0 ? sysconf(_SC_LEVEL2_CACHE_SIZE) : 1 << 20;
  const TreeSpec spec = vocabulary.ToSpec();
  // Bytes of each depth's nodes: 32 descriptor bytes and 8 bytes of links and
  // node ids per node, and 16 bytes of block record per internal node.
  std::vector<double> bytes_at_depth(vocabulary.L() + 2, 0);
  std::vector<int> depth(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) {
    depth[node.id] = depth[node.parent] + 1;  // Parents come first in id order.
    bytes_at_depth[depth[node.id]] += 40 + (node.is_leaf ? 0 : 16);
  }
  int cached_depth = 0;
  double cumulative = 0;
  for (int d = 1; d <= vocabulary.L(); ++d) {
    cumulative += bytes_at_depth[d];
    if (cumulative > static_cast<double>(l2) / 2) break;
    cached_depth = d;
  }
  const std::size_t n = descriptors.size() / 32;
  std::vector<WordId> words(n);
  std::vector<NodeId> leaves(n);
  vocabulary.Quantize(descriptors.data(), n, words.data(), leaves.data(), 0);
  std::vector<std::size_t> children_of(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) ++children_of[node.parent];
  std::vector<NodeId> parent(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) parent[node.id] = node.parent;
  double lines = 0;
  for (std::size_t i = 0; i < n; ++i) {
    for (NodeId node = leaves[i]; node != 0; node = parent[node]) {
      if (depth[node] <= cached_depth) break;
      const double c = static_cast<double>(children_of[parent[node]]);
      lines += std::ceil(c / 2) + (descent == Descent::kRecords ? std::ceil((4 + 5 * c) / 64) : 2);
    }
  }
  return lines / static_cast<double>(n);
}

// Best (smallest) ns per load of the pointer chase, filled by BM_PointerChase.
std::atomic<double> best_ns_per_load{0};

void BM_PointerChase(benchmark::State& state) {
  const VocabularyPtr& tree = RealTree();
  const std::size_t bytes = tree ? tree->memory_bytes() : std::size_t{64} << 20;
  const std::size_t lines = bytes / 64;
  const int chains = static_cast<int>(state.range(0));
  // One random cycle through every line; the chains start evenly spaced on it.
  std::vector<std::uint32_t> order(lines);
  std::iota(order.begin(), order.end(), 0u);
  std::shuffle(order.begin() + 1, order.end(), std::mt19937(99));
  struct alignas(64) Line {
    std::uint64_t next;
    std::uint64_t pad[7];
  };
  std::vector<Line> buffer(lines);
  for (std::size_t i = 0; i < lines; ++i) buffer[order[i]].next = order[(i + 1) % lines];
  std::uint64_t position[32];
  for (int c = 0; c < chains; ++c) position[c] = order[c * (lines / chains)];
  constexpr int kSteps = 1 << 16;
  const auto start = std::chrono::steady_clock::now();
  for (auto _ : state) {
    for (int s = 0; s < kSteps; ++s) {
      for (int c = 0; c < chains; ++c) position[c] = buffer[position[c]].next;
    }
    benchmark::DoNotOptimize(position);
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double loads = static_cast<double>(state.iterations()) * kSteps * chains;
  const double ns = 1e9 * seconds / loads;
  state.counters["ns_per_load"] = ns;
  const double best = best_ns_per_load.load();
  if (best == 0 || ns < best) best_ns_per_load.store(ns);
  state.counters["footprint_MB"] = static_cast<double>(bytes) / 1048576.0;
}
BENCHMARK(BM_PointerChase)
    ->ArgName("chains")
    ->Arg(1)
    ->Arg(2)
    ->Arg(4)
    ->Arg(8)
    ->Arg(16)
    ->Arg(32)
    ->Unit(benchmark::kMillisecond);

void BM_RealTreeTransform1000(benchmark::State& state) {
  const VocabularyPtr& tree = RealTree();
  const std::vector<std::uint8_t>* held_out = HeldOutDescriptors();
  if (!tree || !held_out) {
    state.SkipWithError("shared data missing: train/ or eval/ (set HBRB_DATA_DIR)");
    return;
  }
  const bool with_fv = state.range(0) != 0;
  const bool warm = state.range(1) != 0;
  const Descent descent = state.range(2) != 0 ? Descent::kSections : Descent::kRecords;
  const std::size_t n = held_out->size() / 32;
  const std::size_t batch = warm ? 100 : 1000;
  BowVector bow;
  FeatureVector fv;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::size_t first = warm ? 0 : (next++ * batch) % (n - batch);
    tree->Transform(held_out->data() + first * 32, batch, &bow, with_fv ? &fv : nullptr, 4,
                    SimdLevel::kBest, descent);
    benchmark::DoNotOptimize(bow.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * batch));
  state.SetLabel(descent == Descent::kSections ? "sections (baseline)" : "records");
  const double cold_lines = ColdLinesPerDescriptor(*tree, *held_out, descent);
  state.counters["cold_lines"] = cold_lines;
  state.counters["words"] = static_cast<double>(tree->num_words());
  state.counters["best_ns_per_load"] = best_ns_per_load.load();
  state.counters["model_us_per_1000"] = warm ? 0.0 : cold_lines * best_ns_per_load.load();
}
// sections:1 is the baseline: the same transform descending over the native
// file's sections, as every transform did before the descent records.
BENCHMARK(BM_RealTreeTransform1000)
    ->ArgNames({"fv", "warm", "sections"})
    ->Args({0, 1, 0})
    ->Args({1, 1, 0})
    ->Args({0, 0, 0})
    ->Args({0, 0, 1})
    ->Args({1, 0, 0})
    ->Args({1, 0, 1})
    ->Unit(benchmark::kMicrosecond);

void BM_RealTreeTransformBatch(benchmark::State& state) {
  const VocabularyPtr& tree = RealTree();
  const std::vector<std::uint8_t>* held_out = HeldOutDescriptors();
  if (!tree || !held_out) {
    state.SkipWithError("shared data missing: train/ or eval/ (set HBRB_DATA_DIR)");
    return;
  }
  const std::size_t n = held_out->size() / 32;
  std::vector<Vocabulary::DescriptorSpan> images(8);
  std::vector<BowVector> bows;
  std::vector<FeatureVector> fvs;
  std::size_t next = static_cast<std::size_t>(state.thread_index()) * 37;
  for (auto _ : state) {
    for (auto& image : images) {
      image.data = held_out->data() + ((next++ * 1000) % (n - 1000)) * 32;
      image.count = 1000;
    }
    tree->TransformBatch(images, &bows, &fvs, 4);
    benchmark::DoNotOptimize(bows.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * 8000));
}
BENCHMARK(BM_RealTreeTransformBatch)
    ->Threads(1)
    ->Threads(2)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
