// Vocabulary training on real ORB descriptors from the shared training images:
//  - k=10, L=4 on ~270k descriptors (the first 300 images of imagenet-sample);
//  - k=10, L=6 on all of train/ (~1.4M descriptors);
//  - the whole hbrb_train pipeline on train/ (listing, ORB extraction, training,
//    writing the vocabulary);
//  - BM_TrainK10L6_StopRule: the real k-means stopping rule
//    (TrainOptions::relative_tolerance) against relative_tolerance 0 in one run.
// heldout_distortion is the mean Hamming distance of the eval/ images'
// descriptors (never trained on) to their query-time word.
// Descriptors are extracted once and cached in descriptor files under the temp
// folder. Time is the clustering time the trainer reports (manual time);
// peak_rss is the process peak during the run (the peak is reset before it),
// rss_budget the allowed 64 B per descriptor + the tree + 200 MB (the peak
// includes the benchmark's own cached copy of the input, 32 B per descriptor);
// process_cpu_s the CPU time of all threads, a better measure than wall time on
// a machine shared with other work.
// Run one benchmark per process for a clean peak, e.g.
//   train_bench --benchmark_filter=BM_TrainK10L6
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include "bench_support.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

void ResetPeakRss() { std::ofstream("/proc/self/clear_refs") << "5"; }

// User plus system CPU time of the whole process (all threads), seconds.
double ProcessCpuSeconds() {
  struct rusage usage {};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

// Cached descriptors of the first `limit` images (0 = all) of a data folder.
const TrainingSet* CachedSet(const std::string& relative, std::size_t limit) {
  static std::map<std::string, TrainingSet> cache;
  const std::string key = relative + "#" + std::to_string(limit);
  auto it = cache.find(key);
  if (it != cache.end()) return &it->second;
  const fs::path folder = testing::DataPath(relative);
  if (folder.empty()) return nullptr;
  std::string name = relative + "-" + std::to_string(limit);
  for (char& c : name) {
    if (c == '/') c = '_';
  }
  const fs::path file = fs::temp_directory_path() / ("hbrb-bench-train-" + name + ".desc");
  TrainingSet set;
  try {
    set = ReadDescriptorFile(file.string());
  } catch (const Error&) {
    std::vector<std::string> paths = ListImages({folder.string()});
    if (limit > 0 && paths.size() > limit) paths.resize(limit);
    set = ExtractTrainingSet(paths, OrbOptions(), 0, nullptr);
    WriteDescriptorFile(file.string(), set);
  }
  return &cache.emplace(key, std::move(set)).first->second;
}

// ORB descriptors of every eval/ image, never used for training.
const TrainingSet* HeldOutSet() {
  static const TrainingSet* set = []() -> const TrainingSet* {
    const fs::path folder = testing::DataPath("eval");
    if (folder.empty()) return nullptr;
    return new TrainingSet(
        ExtractTrainingSet(ListImages({folder.string()}), OrbOptions(), 2, nullptr));
  }();
  return set;
}

// Mean Hamming distance of the held-out descriptors to their query-time word.
double HeldOutDistortion(const Vocabulary& vocabulary, const TrainingSet& held_out) {
  const TreeSpec spec = vocabulary.ToSpec();
  std::vector<const std::uint8_t*> word_descriptor(vocabulary.num_words());
  for (const NodeRecord& node : spec.nodes) {
    if (node.is_leaf) word_descriptor[node.word] = node.descriptor.data();
  }
  std::vector<WordId> words(held_out.size());
  vocabulary.Quantize(held_out.descriptors.data(), held_out.size(), words.data());
  std::uint64_t sum = 0;
  for (std::size_t i = 0; i < words.size(); ++i) {
    sum += HammingDistance(held_out.descriptors.data() + i * 32, word_descriptor[words[i]]);
  }
  return static_cast<double>(sum) / static_cast<double>(words.size());
}

// relative_tolerance < 0 keeps the TrainOptions default.
void Train(benchmark::State& state, const TrainingSet* set, int L, double relative_tolerance = -1) {
  if (set == nullptr) {
    state.SkipWithError("shared data missing: train/ (set HBRB_DATA_DIR)");
    return;
  }
  TrainOptions options;
  options.k = 10;
  options.L = L;
  options.clusterer = static_cast<Clusterer>(state.range(0));
  options.threads = 2;
  if (relative_tolerance >= 0) options.relative_tolerance = relative_tolerance;
  const TrainingSet* held_out = HeldOutSet();
  TrainStats stats;
  std::size_t peak = 0;
  for (auto _ : state) {
    TrainingSet copy = *set;
    ResetPeakRss();
    const std::size_t base = bench::CurrentRssBytes();
    const double cpu_start = ProcessCpuSeconds();
    TrainResult result = TrainVocabulary(std::move(copy), options);
    state.counters["process_cpu_s"] = ProcessCpuSeconds() - cpu_start;
    stats = result.stats;
    peak = bench::PeakRssBytes();
    state.SetIterationTime(stats.clustering_seconds);
    state.counters["peak_rss_MB"] = static_cast<double>(peak) / 1048576.0;
    state.counters["rss_above_start_MB"] =
        static_cast<double>(peak - std::min(peak, base)) / 1048576.0;
    state.counters["rss_budget_MB"] =
        (64.0 * set->size() + result.vocabulary->memory_bytes() + 200.0 * 1048576.0) / 1048576.0;
    if (held_out != nullptr) {
      state.counters["heldout_distortion"] = HeldOutDistortion(*result.vocabulary, *held_out);
    }
  }
  state.SetLabel(std::string(ClustererName(options.clusterer)) +
                 " relative_tolerance=" + std::to_string(options.relative_tolerance));
  state.counters["train_distortion"] = stats.mean_distortion;
  state.counters["descriptors"] = static_cast<double>(set->size());
  state.counters["words"] = static_cast<double>(stats.words);
  state.counters["dead_words"] = static_cast<double>(stats.dead_words);
  state.counters["mismatch"] = static_cast<double>(stats.mismatched) / stats.descriptors;
  state.counters["weighting_s"] = stats.weighting_seconds;
}

void BM_TrainK10L4_270k(benchmark::State& state) {
  Train(state, CachedSet("train/imagenet-sample", 300), 4);
}
BENCHMARK(BM_TrainK10L4_270k)
    ->ArgName("clusterer")
    ->DenseRange(0, 3)
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

void BM_TrainK10L6_All(benchmark::State& state) { Train(state, CachedSet("train", 0), 6); }
BENCHMARK(BM_TrainK10L6_All)
    ->ArgName("clusterer")
    ->DenseRange(0, 3)
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

// The real k-means stopping rule at k=10, L=6 on all of train/, in one run:
// k-majority (clusterer 1, which the rule does not affect) beside hbrb (0) and
// consistent (3), each with relative_tolerance 0 (stopping only on the centre
// shift or the iteration cap, the behaviour before the rule existed; rule 0)
// and with the default (rule 1).
void BM_TrainK10L6_StopRule(benchmark::State& state) {
  Train(state, CachedSet("train", 0), 6, state.range(1) == 0 ? 0.0 : -1.0);
}
BENCHMARK(BM_TrainK10L6_StopRule)
    ->ArgNames({"clusterer", "rule"})
    ->Args({1, 1})
    ->Args({0, 0})
    ->Args({0, 1})
    ->Args({3, 0})
    ->Args({3, 1})
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

// ORB settings giving ~7,000 descriptors per training image (about 10 M over
// train/): more keypoints, a finer pyramid of 12 levels whose first two are
// the image upscaled, a lower FAST threshold.
OrbOptions DenseOrbOptions() {
  OrbOptions orb;
  orb.max_features = 8000;
  orb.fast_threshold = 5;
  orb.levels = 12;
  orb.scale_factor = 1.15f;
  orb.first_level = 2;
  return orb;
}

// The paper's data scale: k=10, L=6 consistent training of ~10 M real
// descriptors (DenseOrbOptions over train/, extracted once into a descriptor
// file in the temp folder, ~330 MB). The set is read from that file before
// each run and moved into the trainer, so the peak is the trainer's own plus
// the process's baseline. Time is the whole TrainVocabulary call (wall);
// a progress line goes to stderr every 5 s.
void BM_TrainK10L6_10M(benchmark::State& state) {
  const fs::path folder = testing::DataPath("train");
  if (folder.empty()) {
    state.SkipWithError("shared data missing: train/ (set HBRB_DATA_DIR)");
    return;
  }
  const fs::path file = fs::temp_directory_path() / "hbrb-bench-train-dense-10M.desc";
  if (!fs::exists(file)) {
    ExtractionReport report;
    WriteDescriptorFile(file.string(), ExtractTrainingSet(ListImages({folder.string()}),
                                                          DenseOrbOptions(), 2, &report));
  }
  TrainOptions options;
  options.clusterer = static_cast<Clusterer>(state.range(0));
  options.threads = 2;
  options.record_training_words = false;
  TrainCallbacks callbacks;
  callbacks.progress_interval_seconds = 5;
  callbacks.on_progress = [](const TrainProgress& p) {
    const std::string left =
        p.remaining_seconds >= 0
            ? ", ~" + std::to_string(static_cast<int>(p.remaining_seconds + 0.5)) + " s left"
            : "";
    std::fprintf(stderr, "%s: level %d, %zu nodes, %.1f%% of descriptor-levels, %.0f s elapsed%s\n",
                 p.stage.c_str(), p.level, p.nodes_done,
                 100.0 * static_cast<double>(p.descriptors_processed) /
                     static_cast<double>(std::max<std::size_t>(p.descriptors_total, 1)),
                 p.elapsed_seconds, left.c_str());
  };
  TrainStats stats;
  for (auto _ : state) {
    TrainingSet set = ReadDescriptorFile(file.string());
    ResetPeakRss();
    const std::size_t base = bench::CurrentRssBytes();
    const double cpu_start = ProcessCpuSeconds();
    TrainResult result = TrainVocabulary(std::move(set), options, callbacks);
    stats = result.stats;
    state.SetIterationTime(stats.total_seconds);
    state.counters["process_cpu_s"] = ProcessCpuSeconds() - cpu_start;
    const std::size_t peak = bench::PeakRssBytes();
    state.counters["peak_rss_MB"] = static_cast<double>(peak) / 1048576.0;
    state.counters["rss_at_start_MB"] = static_cast<double>(base) / 1048576.0;
  }
  state.SetLabel(ClustererName(options.clusterer));
  state.counters["descriptors"] = static_cast<double>(stats.descriptors);
  state.counters["images"] = static_cast<double>(stats.images);
  state.counters["words"] = static_cast<double>(stats.words);
  state.counters["dead_words"] = static_cast<double>(stats.dead_words);
  state.counters["mismatch"] = static_cast<double>(stats.mismatched) / stats.descriptors;
  state.counters["clustering_s"] = stats.clustering_seconds;
}
BENCHMARK(BM_TrainK10L6_10M)
    ->ArgName("clusterer")
    ->Arg(3)
    ->Arg(1)
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

// The hbrb_train pipeline on all 1500 training images, extraction included.
void BM_HbrbTrainPipeline_All(benchmark::State& state) {
  const fs::path folder = testing::DataPath("train");
  if (folder.empty()) {
    state.SkipWithError("shared data missing: train/ (set HBRB_DATA_DIR)");
    return;
  }
  const fs::path out = fs::temp_directory_path() / "hbrb-bench-train-pipeline.bin";
  double extraction = 0, clustering = 0;
  for (auto _ : state) {
    ResetPeakRss();
    const double cpu_start = ProcessCpuSeconds();
    const auto start = std::chrono::steady_clock::now();
    ExtractionReport report;
    TrainingSet set = ExtractTrainingSet(ListImages({folder.string()}), OrbOptions(), 2, &report);
    TrainOptions options;
    options.k = 10;
    options.L = 6;
    options.threads = 2;
    options.clusterer = static_cast<Clusterer>(state.range(0));
    TrainResult result = TrainVocabulary(std::move(set), options);
    SaveVocabulary(*result.vocabulary, out.string(), VocabularyFormat::kOrbSlamBinary);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    state.SetIterationTime(seconds);
    state.counters["process_cpu_s"] = ProcessCpuSeconds() - cpu_start;
    extraction = report.seconds;
    clustering = result.stats.clustering_seconds;
    state.counters["peak_rss_MB"] = static_cast<double>(bench::PeakRssBytes()) / 1048576.0;
    state.counters["descriptors"] = static_cast<double>(report.descriptors);
  }
  state.SetLabel(ClustererName(static_cast<Clusterer>(state.range(0))));
  state.counters["extraction_s"] = extraction;
  state.counters["clustering_s"] = clustering;
  fs::remove(out);
}
BENCHMARK(BM_HbrbTrainPipeline_All)
    ->ArgName("clusterer")
    ->Arg(0)
    ->Arg(3)
    ->UseManualTime()
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
