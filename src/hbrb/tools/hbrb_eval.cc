// hbrb_eval: compares vocabularies on held-out images; `hbrb_eval loops`
// compares them at loop detection and place recognition on real sequences.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "hbrb/eval/evaluate.h"
#include "hbrb/eval/loop_eval_command.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

namespace {

constexpr const char* kUsage = R"(usage: hbrb_eval --vocab FILE... --images DIR_OR_LIST... [options]
       hbrb_eval loops --vocab [NAME=]FILE... [options]

The first form compares vocabularies on held-out images and their synthetic
revisits. `hbrb_eval loops` runs data/eval/rtabmap-loops through loop detection
and data/eval/kitti07 as place recognition for every vocabulary and prints one
table (options: `hbrb_eval loops --help`).

  --vocab FILE...           vocabularies to compare (any readable format); a
                            FILE.stats.json written by hbrb_train next to one adds its
                            training time, peak memory and train/query mismatch
  --images DIR_OR_LIST...   held-out images (the database; each gets one synthetic revisit)
  --distractors DIR_OR_LIST...  extra database images
  --limit N                 use at most N held-out images (all)
  --seed N                  seed of the revisits and random pairs (1)
  --threads N               worker threads, 0 = all (0)
  --levelsup N              FeatureVector level above the words (4)
  --random-pairs N          random pairs for the collision rate (100000)
  --distribute              ORB-SLAM-style keypoint distribution
  --features N              ORB features per image (1000)
  --csv FILE                write the results as CSV (hbrb_eval.csv)
  --help                    this text
)";

[[noreturn]] void Usage(const std::string& message) {
  std::cerr << "hbrb_eval: " << message << "\n\n" << kUsage;
  std::exit(2);
}

std::map<std::string, std::vector<std::string>> Parse(int argc, char** argv) {
  static const std::vector<std::string> kMulti = {"--vocab", "--images", "--distractors"};
  static const std::vector<std::string> kFlags = {"--distribute", "--help"};
  std::map<std::string, std::vector<std::string>> args;
  for (int i = 1; i < argc; ++i) {
    const std::string key = argv[i];
    if (key.rfind("--", 0) != 0) Usage("unexpected argument '" + key + "'");
    if (std::find(kFlags.begin(), kFlags.end(), key) != kFlags.end()) {
      args[key];
      continue;
    }
    if (i + 1 >= argc) Usage(key + " needs a value");
    std::vector<std::string>& list = args[key];
    list.push_back(argv[++i]);
    const bool multi = std::find(kMulti.begin(), kMulti.end(), key) != kMulti.end();
    while (multi && i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) {
      list.push_back(argv[++i]);
    }
  }
  return args;
}

long Number(const std::map<std::string, std::vector<std::string>>& args, const std::string& key,
            long fallback) {
  auto it = args.find(key);
  if (it == args.end()) return fallback;
  char* end = nullptr;
  const long v = std::strtol(it->second.back().c_str(), &end, 10);
  if (*end != '\0') Usage(key + ": '" + it->second.back() + "' is not an integer");
  return v;
}

// A value of the flat JSON written by hbrb_train.
std::optional<std::string> JsonValue(const std::string& text, const std::string& key) {
  const std::string quoted = "\"" + key + "\"";
  std::size_t at = text.find(quoted);
  if (at == std::string::npos) return std::nullopt;
  at = text.find(':', at + quoted.size());
  if (at == std::string::npos) return std::nullopt;
  std::size_t begin = text.find_first_not_of(" \t", at + 1);
  std::size_t end = text.find_first_of(",\n}", begin);
  std::string value = text.substr(begin, end - begin);
  if (!value.empty() && value.front() == '"') value = value.substr(1, value.size() - 2);
  return value;
}

std::string Fixed(double v, int digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", digits, v);
  return buffer;
}

std::string BaseName(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && std::string(argv[1]) == "loops") {
    return hbrb::tools::LoopEvalMain("hbrb_eval loops", argc, argv, 2);
  }
  const auto args = Parse(argc, argv);
  if (args.count("--help")) {
    std::cout << kUsage;
    return 0;
  }
  if (!args.count("--vocab")) Usage("--vocab is required");
  if (!args.count("--images")) Usage("--images is required");
  try {
    hbrb::EvalOptions options;
    options.seed = static_cast<std::uint64_t>(Number(args, "--seed", 1));
    options.threads = static_cast<int>(Number(args, "--threads", 0));
    options.levelsup = static_cast<int>(Number(args, "--levelsup", 4));
    options.random_pairs = static_cast<std::size_t>(Number(args, "--random-pairs", 100000));
    options.orb.max_features = static_cast<int>(Number(args, "--features", 1000));
    options.orb.distribute = args.count("--distribute") != 0;
    std::vector<std::string> images = hbrb::ListImages(args.at("--images"));
    const long limit = Number(args, "--limit", 0);
    if (limit > 0 && images.size() > static_cast<std::size_t>(limit)) images.resize(limit);
    const std::vector<std::string> distractors = args.count("--distractors")
                                                     ? hbrb::ListImages(args.at("--distractors"))
                                                     : std::vector<std::string>{};
    std::cerr << "preparing " << images.size() << " held-out images, their revisits and "
              << distractors.size() << " distractors...\n";
    const hbrb::EvalSet set = hbrb::PrepareEvalSet(images, distractors, options);
    std::cerr << set.originals.num_images() << " images, " << set.originals.size()
              << " descriptors, " << set.true_pairs.size() << " true pairs, "
              << set.random_pairs.size() << " random pairs (" << Fixed(set.seconds, 1) << " s)\n";

    struct Row {
      std::string name, clusterer;
      int L = 0;
      std::map<std::string, std::string> stats;
      hbrb::EvalResult result;
    };
    std::vector<Row> rows;
    for (const std::string& path : args.at("--vocab")) {
      Row row;
      row.name = BaseName(path);
      const hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(path);
      row.L = loaded.vocabulary->L();
      std::ifstream stats_file(path + ".stats.json");
      if (stats_file) {
        std::stringstream text;
        text << stats_file.rdbuf();
        for (const char* key :
             {"clusterer", "mismatch_share", "clustering_seconds", "clustering_cpu_seconds",
              "total_seconds", "peak_rss_bytes", "dead_words"}) {
          if (auto v = JsonValue(text.str(), key)) row.stats[key] = *v;
        }
      }
      row.clusterer = row.stats.count("clusterer") ? row.stats["clusterer"] : "-";
      row.result = hbrb::EvaluateVocabulary(*loaded.vocabulary, set, options);
      std::cerr << path << ": evaluated in " << Fixed(row.result.seconds, 1) << " s\n";
      rows.push_back(std::move(row));
    }

    auto stat = [](const Row& row, const std::string& key, double scale, int digits) {
      auto it = row.stats.find(key);
      if (it == row.stats.end()) return std::string("-");
      return Fixed(std::strtod(it->second.c_str(), nullptr) * scale, digits);
    };
    std::cout << "| vocabulary | clusterer | L | train s | train CPU s | peak MB | words | dead % "
                 "| distortion "
                 "| mismatch % | entropy | word rep | word coll | FV rep | FV coll | R@1 | R@5 | "
                 "R@10 | MRR |\n"
              << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const Row& row : rows) {
      const hbrb::EvalResult& r = row.result;
      const bool has_fv = r.fv_depth >= 1;
      std::cout << "| " << row.name << " | " << row.clusterer << " | " << row.L << " | "
                << stat(row, "clustering_seconds", 1, 2) << " | "
                << stat(row, "clustering_cpu_seconds", 1, 2) << " | "
                << stat(row, "peak_rss_bytes", 1.0 / 1048576.0, 0) << " | " << r.words << " | "
                << Fixed(100.0 * r.dead_words / r.words, 2) << " | " << Fixed(r.mean_distortion, 2)
                << " | " << stat(row, "mismatch_share", 100, 2) << " | "
                << Fixed(r.occupancy_entropy_bits, 2) << " | " << Fixed(r.word_repeatability, 4)
                << " | " << Fixed(r.word_collision, 5) << " | "
                << (has_fv ? Fixed(r.level_repeatability[r.fv_depth - 1], 4) : std::string("-"))
                << " | "
                << (has_fv ? Fixed(r.level_collision[r.fv_depth - 1], 5) : std::string("-"))
                << " | " << Fixed(r.recall_at_1, 3) << " | " << Fixed(r.recall_at_5, 3) << " | "
                << Fixed(r.recall_at_10, 3) << " | " << Fixed(r.mrr, 4) << " |\n";
    }
    std::cout << "\n"
              << (rows.empty() ? 0 : rows[0].result.true_pairs) << " true pairs, "
              << (rows.empty() ? 0 : rows[0].result.random_pairs) << " random pairs, "
              << (rows.empty() ? 0 : rows[0].result.queries) << " queries against "
              << (rows.empty() ? 0 : rows[0].result.database) << " database images.\n";
    std::cout << "\nrepeatability / collision per depth:\n\n| vocabulary |";
    int max_l = 0;
    for (const Row& row : rows) max_l = std::max(max_l, row.L);
    for (int d = 1; d <= max_l; ++d) std::cout << " depth " << d << " |";
    std::cout << "\n|---|";
    for (int d = 1; d <= max_l; ++d) std::cout << "---|";
    std::cout << "\n";
    for (const Row& row : rows) {
      std::cout << "| " << row.name << " |";
      for (int d = 1; d <= max_l; ++d) {
        if (d <= static_cast<int>(row.result.level_repeatability.size())) {
          std::cout << " " << Fixed(row.result.level_repeatability[d - 1], 4) << " / "
                    << Fixed(row.result.level_collision[d - 1], 5) << " |";
        } else {
          std::cout << " - |";
        }
      }
      std::cout << "\n";
    }

    const std::string csv_path = args.count("--csv") ? args.at("--csv").back() : "hbrb_eval.csv";
    std::ofstream csv(csv_path);
    csv << "vocabulary,clusterer,L,clustering_seconds,clustering_cpu_seconds,total_train_seconds,"
           "peak_rss_bytes,words,"
           "dead_words,dead_share,mean_distortion,mismatch_share,occupancy_entropy_bits,"
           "unused_word_share,word_repeatability,word_collision,fv_depth,fv_repeatability,"
           "fv_collision,recall_at_1,recall_at_5,recall_at_10,mrr,true_pairs,random_pairs,"
           "queries,database";
    for (int d = 1; d <= max_l; ++d) csv << ",repeatability_depth" << d << ",collision_depth" << d;
    csv << "\n";
    for (const Row& row : rows) {
      const hbrb::EvalResult& r = row.result;
      const bool has_fv = r.fv_depth >= 1;
      auto raw = [&](const std::string& key) {
        auto it = row.stats.find(key);
        return it == row.stats.end() ? std::string() : it->second;
      };
      csv << row.name << "," << row.clusterer << "," << row.L << "," << raw("clustering_seconds")
          << "," << raw("clustering_cpu_seconds") << "," << raw("total_seconds") << ","
          << raw("peak_rss_bytes") << "," << r.words << "," << r.dead_words << ","
          << double(r.dead_words) / r.words << "," << r.mean_distortion << ","
          << raw("mismatch_share") << "," << r.occupancy_entropy_bits << "," << r.unused_word_share
          << "," << r.word_repeatability << "," << r.word_collision << "," << r.fv_depth << ","
          << (has_fv ? r.level_repeatability[r.fv_depth - 1] : 1.0) << ","
          << (has_fv ? r.level_collision[r.fv_depth - 1] : 1.0) << "," << r.recall_at_1 << ","
          << r.recall_at_5 << "," << r.recall_at_10 << "," << r.mrr << "," << r.true_pairs << ","
          << r.random_pairs << "," << r.queries << "," << r.database;
      for (int d = 1; d <= max_l; ++d) {
        if (d <= static_cast<int>(r.level_repeatability.size())) {
          csv << "," << r.level_repeatability[d - 1] << "," << r.level_collision[d - 1];
        } else {
          csv << ",,";
        }
      }
      csv << "\n";
    }
    std::cerr << "wrote " << csv_path << "\n";
    return 0;
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_eval: " << hbrb::ErrorCodeName(e.code()) << ": " << e.what() << "\n";
    return 1;
  }
}
