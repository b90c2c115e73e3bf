// hbrb_train: trains a vocabulary from images and/or descriptor files.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/util/error.h"

namespace {

constexpr const char* kUsage =
    R"(usage: hbrb_train [--images DIR_OR_LIST...] [--descriptors FILE...] -o OUT [options]

inputs (at least one):
  --images DIR_OR_LIST...    image folders (searched recursively) or list files
  --descriptors FILE...      descriptor files (see src/hbrb/train/descriptor_file.h)
  --save-descriptors FILE    also write every training descriptor to FILE

tree:
  --k N                      branching factor (10)
  --L N                      depth (6)
  --clusterer NAME           hbrb | kmajority | local-brb | consistent (hbrb)
  --max-iterations N         iteration cap per node (100)
  --tolerance X              real k-means stop: largest squared centre shift (1e-8)
  --seed N                   random seed (0)
  --threads N                worker threads, 0 = all (0)
  --weighting NAME           tf-idf | tf | idf | binary (tf-idf)
  --scoring NAME             l1 | l2 | chi-square | kl | bhattacharyya | dot-product (l1)

output:
  -o, --output FILE          vocabulary file
  --format NAME              native | orbslam-txt | orbslam-bin (from the extension)
  --stats FILE               training statistics as JSON (OUT.stats.json)
  --quiet                    no progress output

ORB (defaults: cv::ORB::create(1000, 1.2, 8, 31, 0, 2, HARRIS_SCORE, 31, 20)):
  --features N  --scale-factor X  --levels N  --edge-threshold N  --first-level N
  --wta-k N  --score harris|fast  --patch-size N  --fast-threshold N
  --distribute               ORB-SLAM-style keypoint distribution over the image and levels
  --min-fast-threshold N     FAST threshold for empty cells when distributing (7)
)";

[[noreturn]] void Usage(const std::string& message) {
  std::cerr << "hbrb_train: " << message << "\n\n" << kUsage;
  std::exit(2);
}

struct Args {
  std::map<std::string, std::vector<std::string>> values;
  bool Has(const std::string& key) const { return values.count(key) != 0; }
  std::string Get(const std::string& key, const std::string& fallback) const {
    auto it = values.find(key);
    return it == values.end() || it->second.empty() ? fallback : it->second.back();
  }
};

Args Parse(int argc, char** argv) {
  static const std::vector<std::string> kFlags = {"--distribute", "--quiet", "--help"};
  static const std::vector<std::string> kMulti = {"--images", "--descriptors"};
  Args args;
  for (int i = 1; i < argc; ++i) {
    std::string key = argv[i];
    if (key == "-o") key = "--output";
    if (key.rfind("--", 0) != 0) Usage("unexpected argument '" + key + "'");
    if (std::find(kFlags.begin(), kFlags.end(), key) != kFlags.end()) {
      args.values[key];
      continue;
    }
    const bool multi = std::find(kMulti.begin(), kMulti.end(), key) != kMulti.end();
    std::vector<std::string>& list = args.values[key];
    if (i + 1 >= argc) Usage(key + " needs a value");
    list.push_back(argv[++i]);
    while (multi && i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0 &&
           std::string(argv[i + 1]) != "-o") {
      list.push_back(argv[++i]);
    }
  }
  return args;
}

int ToInt(const Args& args, const std::string& key, int fallback) {
  const std::string v = args.Get(key, "");
  if (v.empty()) return fallback;
  char* end = nullptr;
  const long value = std::strtol(v.c_str(), &end, 10);
  if (*end != '\0') Usage(key + ": '" + v + "' is not an integer");
  return static_cast<int>(value);
}

double ToDouble(const Args& args, const std::string& key, double fallback) {
  const std::string v = args.Get(key, "");
  if (v.empty()) return fallback;
  char* end = nullptr;
  const double value = std::strtod(v.c_str(), &end);
  if (*end != '\0') Usage(key + ": '" + v + "' is not a number");
  return value;
}

std::string Megabytes(std::size_t bytes) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.1f MB", static_cast<double>(bytes) / 1048576.0);
  return buffer;
}

class ProgressLine {
 public:
  explicit ProgressLine(bool quiet) : quiet_(quiet), terminal_(isatty(STDERR_FILENO) != 0) {}
  void Show(const std::string& text) {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (terminal_) {
      std::fprintf(stderr, "\r\033[K%s", text.c_str());
      shown_ = true;
    } else if (now - last_ >= std::chrono::seconds(2)) {
      std::fprintf(stderr, "%s\n", text.c_str());
      last_ = now;
    }
  }
  void Done() {
    if (shown_) std::fprintf(stderr, "\n");
    shown_ = false;
  }

 private:
  bool quiet_;
  bool terminal_;
  bool shown_ = false;
  std::chrono::steady_clock::time_point last_{};
};

std::string Bar(double fraction) {
  const int width = 30;
  const int filled = static_cast<int>(fraction * width + 0.5);
  std::string bar = "[";
  for (int i = 0; i < width; ++i) bar += i < filled ? '#' : '.';
  return bar + "]";
}

}  // namespace

int main(int argc, char** argv) {
  const Args args = Parse(argc, argv);
  if (args.Has("--help")) {
    std::cout << kUsage;
    return 0;
  }
  const std::string output = args.Get("--output", "");
  if (output.empty()) Usage("-o OUT is required");
  if (!args.Has("--images") && !args.Has("--descriptors")) {
    Usage("give --images and/or --descriptors");
  }
  const bool quiet = args.Has("--quiet");
  try {
    const auto start = std::chrono::steady_clock::now();
    hbrb::TrainOptions options;
    options.k = ToInt(args, "--k", options.k);
    options.L = ToInt(args, "--L", options.L);
    options.clusterer = hbrb::ParseClusterer(args.Get("--clusterer", "hbrb"));
    options.max_iterations = ToInt(args, "--max-iterations", options.max_iterations);
    options.polish_iterations = options.max_iterations;
    options.tolerance = ToDouble(args, "--tolerance", options.tolerance);
    options.seed = static_cast<std::uint64_t>(ToInt(args, "--seed", 0));
    options.threads = ToInt(args, "--threads", 0);
    options.weighting = hbrb::ParseWeighting(args.Get("--weighting", "tf-idf"));
    options.scoring = hbrb::ParseScoring(args.Get("--scoring", "l1"));
    options.Check();  // Before the extraction, which can take long.
    const hbrb::VocabularyFormat format = args.Has("--format")
                                              ? hbrb::ParseWritableFormat(args.Get("--format", ""))
                                              : hbrb::FormatFromExtension(output);
    hbrb::OrbOptions orb;
    orb.max_features = ToInt(args, "--features", orb.max_features);
    orb.scale_factor = static_cast<float>(ToDouble(args, "--scale-factor", orb.scale_factor));
    orb.levels = ToInt(args, "--levels", orb.levels);
    orb.edge_threshold = ToInt(args, "--edge-threshold", orb.edge_threshold);
    orb.first_level = ToInt(args, "--first-level", orb.first_level);
    orb.wta_k = ToInt(args, "--wta-k", orb.wta_k);
    const std::string score = args.Get("--score", "harris");
    if (score != "harris" && score != "fast") Usage("--score: expected harris or fast");
    orb.harris_score = score == "harris";
    orb.patch_size = ToInt(args, "--patch-size", orb.patch_size);
    orb.fast_threshold = ToInt(args, "--fast-threshold", orb.fast_threshold);
    orb.distribute = args.Has("--distribute");
    orb.min_fast_threshold = ToInt(args, "--min-fast-threshold", orb.min_fast_threshold);

    ProgressLine line(quiet);
    hbrb::TrainingSet data;
    double extraction_seconds = 0;
    if (args.Has("--images")) {
      const std::vector<std::string> paths = hbrb::ListImages(args.values.at("--images"));
      hbrb::ExtractionReport report;
      data = hbrb::ExtractTrainingSet(
          paths, orb, options.threads, &report, [&](std::size_t done, std::size_t total) {
            line.Show("extracting ORB " + Bar(double(done) / total) + " " + std::to_string(done) +
                      "/" + std::to_string(total) + " images");
          });
      line.Done();
      extraction_seconds = report.seconds;
      for (const std::string& skipped : report.skipped) {
        std::cerr << "hbrb_train: skipped unreadable image " << skipped << "\n";
      }
      if (!quiet) {
        std::cerr << "images: " << report.images_listed << " listed, " << report.images_used
                  << " used, " << report.skipped.size() << " unreadable, "
                  << report.images_without_features << " without features; " << report.descriptors
                  << " descriptors in " << report.seconds << " s\n";
      }
    }
    for (const std::string& file :
         args.Has("--descriptors") ? args.values.at("--descriptors") : std::vector<std::string>{}) {
      hbrb::TrainingSet more = hbrb::ReadDescriptorFile(file);
      if (!quiet)
        std::cerr << file << ": " << more.num_images() << " images, " << more.size()
                  << " descriptors\n";
      if (data.size() == 0) {
        data = std::move(more);
      } else {
        hbrb::AppendTrainingSet(&data, more);
      }
    }
    if (data.size() == 0)
      throw hbrb::Error(hbrb::ErrorCode::kInvalidArgument, "no descriptors to train on");
    if (args.Has("--save-descriptors")) {
      hbrb::WriteDescriptorFile(args.Get("--save-descriptors", ""), data);
    }

    hbrb::TrainCallbacks callbacks;
    callbacks.on_progress = [&](const hbrb::TrainProgress& p) {
      const double fraction =
          p.descriptors_total == 0 ? 0 : double(p.descriptors_processed) / p.descriptors_total;
      char text[200];
      std::snprintf(
          text, sizeof(text), "%s level %d %s %zu nodes, %.1f s elapsed%s", p.stage.c_str(),
          p.level, Bar(fraction).c_str(), p.nodes_done, p.elapsed_seconds,
          p.remaining_seconds >= 0
              ? (", ~" + std::to_string(static_cast<int>(p.remaining_seconds + 0.5)) + " s left")
                    .c_str()
              : "");
      line.Show(text);
    };
    const std::size_t images = data.num_images();
    hbrb::TrainResult result = hbrb::TrainVocabulary(std::move(data), options, callbacks);
    line.Done();
    hbrb::SaveVocabulary(*result.vocabulary, output, format);
    const double total_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const hbrb::TrainStats& s = result.stats;
    const std::size_t peak = hbrb::PeakResidentBytes();
    const std::string stats_path = args.Get("--stats", output + ".stats.json");
    {
      std::ofstream json(stats_path);
      json << "{\n"
           << "  \"clusterer\": \"" << hbrb::ClustererName(options.clusterer) << "\",\n"
           << "  \"k\": " << options.k << ",\n  \"L\": " << options.L << ",\n"
           << "  \"seed\": " << options.seed << ",\n"
           << "  \"images\": " << images << ",\n  \"descriptors\": " << s.descriptors << ",\n"
           << "  \"nodes\": " << s.nodes << ",\n  \"words\": " << s.words << ",\n"
           << "  \"dead_words\": " << s.dead_words << ",\n"
           << "  \"zero_weight_words\": " << s.zero_weight_words << ",\n"
           << "  \"mismatched\": " << s.mismatched << ",\n"
           << "  \"mismatch_share\": " << double(s.mismatched) / s.descriptors << ",\n"
           << "  \"training_distortion\": " << s.mean_distortion << ",\n"
           << "  \"extraction_seconds\": " << extraction_seconds << ",\n"
           << "  \"clustering_seconds\": " << s.clustering_seconds << ",\n"
           << "  \"clustering_cpu_seconds\": " << s.clustering_cpu_seconds << ",\n"
           << "  \"weighting_seconds\": " << s.weighting_seconds << ",\n"
           << "  \"total_seconds\": " << total_seconds << ",\n"
           << "  \"peak_rss_bytes\": " << peak << "\n}\n";
      if (!json) std::cerr << "hbrb_train: cannot write " << stats_path << "\n";
    }
    std::printf(
        "%s: %s k=%d L=%d, %zu images, %zu descriptors, %zu nodes, %zu words, %zu dead words "
        "(%.2f%%), %.2f%% train/query mismatch, mean training distortion %.2f; clustering %.2f s, "
        "weighting %.2f s, total %.2f s, peak memory %s\n",
        output.c_str(), hbrb::ClustererName(options.clusterer), options.k, options.L, images,
        s.descriptors, s.nodes, s.words, s.dead_words, 100.0 * s.dead_words / s.words,
        100.0 * s.mismatched / s.descriptors, s.mean_distortion, s.clustering_seconds,
        s.weighting_seconds, total_seconds, Megabytes(peak).c_str());
    return 0;
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_train: " << hbrb::ErrorCodeName(e.code()) << ": " << e.what() << "\n";
    return 1;
  }
}
