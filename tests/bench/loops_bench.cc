// Loop detection: LoopDetector::Detect with the geometric check on real
// 1000-feature frames (KITTI 07, 1226x370), the map being the even frames and
// the queries the odd ones, so that every query reaches the geometric check.
// Counters: p50_ms / p90_ms per Detect, and the share of queries verified.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "hbrb/eval/loop_eval.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "test_support.h"

namespace hbrb {
namespace {

struct LoopBenchData {
  VocabularyPtr vocabulary;
  std::vector<Frame> frames;
  std::vector<Frame> other_places;  // BSDS500 photographs, none of them a KITTI place.
  std::string missing;
};

const LoopBenchData& Data() {
  static const LoopBenchData data = [] {
    LoopBenchData d;
    // HBRB_LOOPS_BENCH_VOCABULARY overrides the vocabulary (e.g. a trained one).
    const char* override_path = std::getenv("HBRB_LOOPS_BENCH_VOCABULARY");
    const std::filesystem::path vocabulary =
        override_path && *override_path
            ? std::filesystem::path(override_path)
            : testing::DataPath("interop/dbow3-k10L5/vocabulary.yml.gz");
    const std::filesystem::path images = testing::DataPath("eval/kitti07/image_0");
    if (vocabulary.empty() || images.empty()) {
      d.missing = "shared data missing under " + testing::DataDir().string() +
                  " (interop/dbow3-k10L5, eval/kitti07; set HBRB_DATA_DIR)";
      return d;
    }
    d.vocabulary = LoadVocabulary(vocabulary.string()).vocabulary;
    std::vector<std::string> paths = ListImages({images.string()});
    paths.resize(std::min<std::size_t>(paths.size(), 160));
    OrbOptions orb;
    orb.max_features = 1000;
    d.frames = ExtractFrames(paths, orb, 0);
    const std::filesystem::path others = testing::DataPath("train/bsds500");
    if (!others.empty()) {
      std::vector<std::string> other_paths = ListImages({others.string()});
      other_paths.resize(std::min<std::size_t>(other_paths.size(), 250));
      d.other_places = ExtractFrames(other_paths, orb, 0);
    }
    return d;
  }();
  return data;
}

double Percentile(std::vector<double> values, double share) {
  if (values.empty()) return 0;
  const std::size_t at = std::min(
      values.size() - 1, static_cast<std::size_t>(share * static_cast<double>(values.size())));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(at), values.end());
  return values[at];
}

// range(0): extra candidate entries besides the 80 map frames, to load the
// inverted index: frames of 250 other photographs, cycled.
void BM_DetectLoopWithGeometry(benchmark::State& state) {
  const LoopBenchData& data = Data();
  if (data.missing.empty() && state.range(0) > 0 && data.other_places.empty()) {
    state.SkipWithError("shared data missing: train/bsds500 (set HBRB_DATA_DIR)");
    return;
  }
  if (!data.missing.empty()) {
    state.SkipWithError(data.missing.c_str());
    return;
  }
  LoopDetectorOptions options;
  options.recent_exclusion = 0;      // Neighbours are the revisits here.
  options.temporal_consistency = 1;  // Every query with a candidate reaches the check.
  options.verify_geometry = true;
  LoopDetector detector(data.vocabulary, options);
  const auto extra = static_cast<std::size_t>(state.range(0));
  for (std::size_t e = 0; e < extra && !data.other_places.empty(); ++e) {
    const Frame& other = data.other_places[e % data.other_places.size()];
    BowVector bow;
    data.vocabulary->Transform(other.descriptors.data(),
                               other.descriptors.size() / kDescriptorBytes, &bow);
    detector.AttachGeometry(detector.database()->Add(std::move(bow)), other);
  }
  std::vector<const Frame*> queries;
  for (std::size_t i = 0; i < data.frames.size(); ++i) {
    if (i % 2 == 0) {
      detector.Detect(data.frames[i], true);
    } else {
      queries.push_back(&data.frames[i]);
    }
  }
  std::size_t features = 0;
  for (const Frame* q : queries) features += q->keypoints.size();

  std::vector<double> milliseconds;
  std::size_t next = 0;
  std::size_t verified = 0;
  std::size_t checked = 0;
  for (auto _ : state) {
    const Frame& query = *queries[next];
    next = (next + 1) % queries.size();
    const auto start = std::chrono::steady_clock::now();
    LoopResult result = detector.Detect(query, false);
    const auto stop = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(result);
    milliseconds.push_back(std::chrono::duration<double, std::milli>(stop - start).count());
    checked += (result.status == LoopStatus::kLoop || result.status == LoopStatus::kFailedGeometry)
                   ? 1
                   : 0;
    verified += result.detected() ? 1 : 0;
  }
  const double iterations = static_cast<double>(milliseconds.size());
  state.counters["p50_ms"] = Percentile(milliseconds, 0.5);
  state.counters["p90_ms"] = Percentile(milliseconds, 0.9);
  state.counters["checked_share"] = static_cast<double>(checked) / iterations;
  state.counters["verified_share"] = static_cast<double>(verified) / iterations;
  state.counters["features"] = static_cast<double>(features) / static_cast<double>(queries.size());
  state.counters["entries"] = static_cast<double>(detector.database()->size());
}
BENCHMARK(BM_DetectLoopWithGeometry)->Arg(0)->Arg(5000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
