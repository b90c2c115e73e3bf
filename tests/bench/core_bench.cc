// Vocabulary core: transform, load, parse, score and memory on a full
// k=10, L=6 tree (1,111,110 nodes, 10^6 words; synthetic descriptors), and
// transform on a real trained k=10, L=6 tree with real descriptors beside a
// limit model measured in the same run (BM_RealTree*, BM_PointerChase):
//  - BM_PointerChase/chains:c/pages:p: c independent dependent-load chains
//    through a random cyclic permutation of cache lines over a buffer as
//    large as the real tree (pages:1 allocated as the tree is, on huge pages;
//    pages:0 on 4 KiB pages); ns_per_load is the time per load, so chains:1 is
//    the latency of a random access at the tree's footprint and chains:32 the
//    cost of a line when the machine overlaps as many misses as it can.
//  - BM_RealTreeTransform1000/fv:f/warm:w: Transform of 1000 held-out
//    descriptors (eval/ images) on the tree trained on all of train/
//    (k-majority, cached in the temp folder). warm:1 repeats 100 descriptors
//    whose paths then stay in L2. Cold runs carry the limit model (LimitModel):
//    the larger of the memory floor (the lines a descent reads from L3 and
//    from DRAM, each at the 32-chain cost measured then at that footprint) and
//    the compute floor (the same transform on 100 descriptors whose paths are
//    cached, measured then), since the descent overlaps the two.
//    sections:1 descends over the native file's sections instead of the
//    descent records: the baseline kernel, in the same run.
//  - BM_RealTreeTransformBatch/threads:t: t threads each transforming 8
//    images of 1000 descriptors per TransformBatch call.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>
#include <string>

#include "bench_support.h"
#include "hbrb/core/kernels.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/sort_keys.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/util/aligned_buffer.h"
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

// The transform's radix sort (SortKeys) of n (word << 32 | feature) keys in
// feature order, words of `bits` bits: 1000 keys of 20 bits are a bag of words
// of the real tree, 7 bits the FeatureVector's nodes at levelsup 4.
void BM_SortKeys(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int bits = static_cast<int>(state.range(1));
  std::mt19937 rng(3);
  std::vector<std::uint64_t> input(n);
  const std::uint32_t max_high = (std::uint32_t{1} << bits) - 1;
  for (std::size_t i = 0; i < n; ++i) input[i] = (std::uint64_t{rng() & max_high} << 32) | i;
  std::vector<std::uint64_t> keys, scratch;
  for (auto _ : state) {
    keys = input;
    SortKeys(max_high, &keys, &scratch);
    benchmark::DoNotOptimize(keys.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * n));
}
BENCHMARK(BM_SortKeys)
    ->ArgNames({"keys", "bits"})
    ->Args({1000, 20})
    ->Args({1000, 7})
    ->Args({100, 20})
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

// Cache's size in bytes from sysfs (index3 is the L3), 0 where unknown;
// sysconf's L3 figure is not the guest's on every virtual machine.
std::size_t CacheBytes(int index) {
  std::ifstream in("/sys/devices/system/cpu/cpu0/cache/index" + std::to_string(index) + "/size");
  std::size_t value = 0;
  char unit = 0;
  if (!(in >> value)) return 0;
  in >> unit;
  return unit == 'K' ? value << 10 : unit == 'M' ? value << 20 : value;
}

// Lines one descent reads, averaged over the held-out descriptors, by where
// they come from: the levels whose nodes fit in half the L2 are cached; the
// next ones, up to half the L3, come from L3; the rest from DRAM. Per level,
// for a node of c children: over the records, the c descriptors and the table
// (ceil(c / 2) + ceil((4 + 5c) / 64) lines); over the sections, the c
// descriptors, one refs line and the next block record (ceil(c / 2) + 2).
struct ColdLines {
  double l3 = 0;
  double dram = 0;
};

ColdLines ColdLinesPerDescriptor(const Vocabulary& vocabulary,
                                 const std::vector<std::uint8_t>& descriptors, Descent descent) {
  const std::size_t l2 = CacheBytes(2) > 0 ? CacheBytes(2) : std::size_t{1} << 20;
  const std::size_t l3 = std::max(CacheBytes(3), l2);
  const TreeSpec spec = vocabulary.ToSpec();
  // Bytes of each depth's nodes: 32 descriptor bytes and 8 bytes of links and
  // node ids per node, and 16 bytes of block record per internal node.
  std::vector<double> bytes_at_depth(vocabulary.L() + 2, 0);
  std::vector<int> depth(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) {
    depth[node.id] = depth[node.parent] + 1;  // Parents come first in id order.
    bytes_at_depth[depth[node.id]] += 40 + (node.is_leaf ? 0 : 16);
  }
  int l2_depth = 0;
  int l3_depth = 0;
  double cumulative = 0;
  for (int d = 1; d <= vocabulary.L(); ++d) {
    cumulative += bytes_at_depth[d];
    if (cumulative <= static_cast<double>(l2) / 2) l2_depth = d;
    if (cumulative <= static_cast<double>(l3) / 2) l3_depth = d;
  }
  const std::size_t n = descriptors.size() / 32;
  std::vector<WordId> words(n);
  std::vector<NodeId> leaves(n);
  vocabulary.Quantize(descriptors.data(), n, words.data(), leaves.data(), 0);
  std::vector<std::size_t> children_of(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) ++children_of[node.parent];
  std::vector<NodeId> parent(spec.nodes.size() + 1, 0);
  for (const NodeRecord& node : spec.nodes) parent[node.id] = node.parent;
  ColdLines lines;
  for (std::size_t i = 0; i < n; ++i) {
    for (NodeId node = leaves[i]; node != 0; node = parent[node]) {
      if (depth[node] <= l2_depth) break;
      const double c = static_cast<double>(children_of[parent[node]]);
      const double level =
          std::ceil(c / 2) + (descent == Descent::kRecords ? std::ceil((4 + 5 * c) / 64) : 2);
      (depth[node] <= l3_depth ? lines.l3 : lines.dram) += level;
    }
  }
  lines.l3 /= static_cast<double>(n);
  lines.dram /= static_cast<double>(n);
  return lines;
}

// One random cycle through every 64-byte line of a buffer, walked by
// independent chains that start evenly spaced on it.
class ChaseCycle {
 public:
  // tree_pages: allocated as the tree is (AlignedBuffer, huge pages), else on
  // a std::vector's 4 KiB pages.
  ChaseCycle(std::size_t bytes, bool tree_pages) : lines_(bytes / 64) {
    std::vector<std::uint32_t> order(lines_);
    std::iota(order.begin(), order.end(), 0u);
    std::shuffle(order.begin() + 1, order.end(), std::mt19937(99));
    if (tree_pages) {
      huge_pages_ = AlignedBuffer(lines_ * sizeof(Line));
      buffer_ = reinterpret_cast<Line*>(huge_pages_.data());
    } else {
      small_pages_.resize(lines_);
      buffer_ = small_pages_.data();
    }
    for (std::size_t i = 0; i < lines_; ++i) buffer_[order[i]].next = order[(i + 1) % lines_];
    for (int c = 0; c < kMaxChains; ++c) position_[c] = order[c * (lines_ / kMaxChains)];
  }

  static constexpr int kMaxChains = 32;

  // Walks `steps` loads on each of `chains` chains, each chain going on from
  // where the last walk left it (so that no walk finds its lines cached by
  // the one before); returns a value that depends on every load.
  std::uint64_t Walk(int chains, int steps) {
    std::uint64_t position[kMaxChains];
    for (int c = 0; c < chains; ++c) position[c] = position_[c];
    for (int s = 0; s < steps; ++s) {
      for (int c = 0; c < chains; ++c) position[c] = buffer_[position[c]].next;
    }
    std::uint64_t sum = 0;
    for (int c = 0; c < chains; ++c) {
      position_[c] = position[c];
      sum += position[c];
    }
    return sum;
  }

  // The best of three walks, in ns per load.
  double NsPerLoad(int chains, int steps) {
    double best = 0;
    for (int round = 0; round < 3; ++round) {
      const auto start = std::chrono::steady_clock::now();
      benchmark::DoNotOptimize(Walk(chains, steps));
      const double ns =
          std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - start)
              .count() /
          (static_cast<double>(chains) * steps);
      if (round == 0 || ns < best) best = ns;
    }
    return best;
  }

 private:
  struct alignas(64) Line {
    std::uint64_t next;
    std::uint64_t pad[7];
  };
  std::size_t lines_;
  std::vector<Line> small_pages_;
  AlignedBuffer huge_pages_;
  Line* buffer_ = nullptr;
  std::uint64_t position_[kMaxChains] = {};
};

std::size_t TreeFootprint() {
  const VocabularyPtr& tree = RealTree();
  return tree ? tree->memory_bytes() : std::size_t{64} << 20;
}

void BM_PointerChase(benchmark::State& state) {
  const int chains = static_cast<int>(state.range(0));
  ChaseCycle cycle(TreeFootprint(), state.range(1) != 0);
  constexpr int kSteps = 1 << 16;
  const auto start = std::chrono::steady_clock::now();
  for (auto _ : state) benchmark::DoNotOptimize(cycle.Walk(chains, kSteps));
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double loads = static_cast<double>(state.iterations()) * kSteps * chains;
  state.counters["ns_per_load"] = 1e9 * seconds / loads;
  state.counters["footprint_MB"] = static_cast<double>(TreeFootprint()) / 1048576.0;
}
BENCHMARK(BM_PointerChase)
    ->ArgNames({"chains", "pages"})
    ->ArgsProduct({{1, 2, 4, 8, 16, 32}, {1, 0}})
    ->Unit(benchmark::kMillisecond);

// The limit of a cold transform of 1000 descriptors, measured when it is
// asked for: the memory floor is the lines from L3 and from DRAM, each at the
// cost of a line with 32 misses in flight over a footprint of that kind (a
// quarter of the L3; the tree's size), and the compute floor the transform of
// 100 descriptors whose paths are cached. The descent overlaps the two, so
// the limit is the larger.
struct LimitModel {
  ColdLines lines;
  double l3_ns_per_line = 0;
  double dram_ns_per_line = 0;
  double compute_us_per_1000 = 0;
  double memory_us_per_1000() const {
    return lines.l3 * l3_ns_per_line + lines.dram * dram_ns_per_line;
  }
  double us_per_1000() const { return std::max(memory_us_per_1000(), compute_us_per_1000); }
};

LimitModel MeasureLimitModel(const Vocabulary& tree, const std::vector<std::uint8_t>& held_out,
                             Descent descent, bool with_fv) {
  static ChaseCycle dram(TreeFootprint(), true);
  static ChaseCycle l3(std::max(CacheBytes(3), CacheBytes(2) * 4) / 4, true);
  LimitModel model;
  // The lines depend on the tree and the descent alone: counted once each.
  static const ColdLines record_lines = ColdLinesPerDescriptor(tree, held_out, Descent::kRecords);
  static const ColdLines section_lines = ColdLinesPerDescriptor(tree, held_out, Descent::kSections);
  model.lines = descent == Descent::kRecords ? record_lines : section_lines;
  model.dram_ns_per_line = dram.NsPerLoad(ChaseCycle::kMaxChains, 1 << 12);
  model.l3_ns_per_line = l3.NsPerLoad(ChaseCycle::kMaxChains, 1 << 12);
  BowVector bow;
  FeatureVector fv;
  double best = 0;
  for (int round = 0; round < 200; ++round) {
    const auto start = std::chrono::steady_clock::now();
    tree.Transform(held_out.data(), 100, &bow, with_fv ? &fv : nullptr, 4, SimdLevel::kBest,
                   descent);
    const double us =
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    if (round >= 10 && (round == 10 || us < best)) best = us;
  }
  model.compute_us_per_1000 = best * 10;
  return model;
}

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
  state.counters["words"] = static_cast<double>(tree->num_words());
  if (!warm) {
    const LimitModel model = MeasureLimitModel(*tree, *held_out, descent, with_fv);
    state.counters["lines_l3"] = model.lines.l3;
    state.counters["lines_dram"] = model.lines.dram;
    state.counters["l3_ns_per_line"] = model.l3_ns_per_line;
    state.counters["dram_ns_per_line"] = model.dram_ns_per_line;
    state.counters["memory_us_per_1000"] = model.memory_us_per_1000();
    state.counters["compute_us_per_1000"] = model.compute_us_per_1000;
    state.counters["model_us_per_1000"] = model.us_per_1000();
  }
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
