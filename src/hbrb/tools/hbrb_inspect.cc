// hbrb_inspect: prints what a vocabulary file holds.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <nlohmann/json.hpp>
#include <string>

#include "hbrb/core/types.h"
#include "hbrb/eval/loop_eval_command.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

int main(int argc, char** argv) {
  std::string path;
  CLI::App app(
      "Reads the vocabulary FILE (any readable format, recognised by content) and\n"
      "prints its format, k, L, scoring and weighting types, node and word counts,\n"
      "dead words (weight 0), the nodes and words per depth and the identity\n"
      "(\"checksum\", docs/formats.md section 2.6).",
      "hbrb_inspect");
  app.formatter(std::make_shared<hbrb::tools::UsageFormatter>("usage: hbrb_inspect FILE"));
  app.set_version_flag("--version", std::string("hbrb_inspect ") + HBRB_VERSION);
  app.add_option("FILE", path, "vocabulary to read")->required();
  bool as_json = false;
  app.add_flag("--json", as_json, "print one JSON document (the same names as the text)");
  app.footer("Exit status: 0 success, 1 unreadable or corrupt file, 2 bad usage.");
  if (const int code = hbrb::tools::ParseCli(app, argc, argv); code >= 0) return code;
  try {
    hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(path);
    const hbrb::Vocabulary& vocabulary = *loaded.vocabulary;
    hbrb::TreeStats stats = vocabulary.Stats();
    char identity[16];
    std::snprintf(identity, sizeof(identity), "%08x", vocabulary.checksum());
    if (as_json) {
      const nlohmann::json document = {{"file", path},
                                       {"format", hbrb::FormatName(loaded.format)},
                                       {"gzip", loaded.gzipped},
                                       {"k", vocabulary.k()},
                                       {"L", vocabulary.L()},
                                       {"scoring", hbrb::ScoringName(vocabulary.scoring())},
                                       {"weighting", hbrb::WeightingName(vocabulary.weighting())},
                                       {"nodes", vocabulary.num_nodes()},
                                       {"words", vocabulary.num_words()},
                                       {"dead_words", stats.dead_words},
                                       {"nodes_at_depth", stats.nodes_at_depth},
                                       {"words_at_depth", stats.words_at_depth},
                                       {"memory_bytes", vocabulary.memory_bytes()},
                                       {"checksum", identity}};
      std::printf("%s\n", document.dump(2).c_str());
      return 0;
    }
    std::printf("file: %s\n", path.c_str());
    std::printf("format: %s%s\n", hbrb::FormatName(loaded.format), loaded.gzipped ? " (gzip)" : "");
    std::printf("k: %d\n", vocabulary.k());
    std::printf("L: %d\n", vocabulary.L());
    std::printf("scoring: %s (%d)\n", hbrb::ScoringName(vocabulary.scoring()),
                static_cast<int>(vocabulary.scoring()));
    std::printf("weighting: %s (%d)\n", hbrb::WeightingName(vocabulary.weighting()),
                static_cast<int>(vocabulary.weighting()));
    std::printf("nodes: %zu\n", vocabulary.num_nodes());
    std::printf("words: %zu\n", vocabulary.num_words());
    std::printf("dead words: %zu\n", stats.dead_words);
    std::printf("depth histogram (depth: nodes, words):\n");
    for (std::size_t depth = 0; depth < stats.nodes_at_depth.size(); ++depth) {
      std::size_t words = depth < stats.words_at_depth.size() ? stats.words_at_depth[depth] : 0;
      std::printf("  %zu: %zu, %zu\n", depth, stats.nodes_at_depth[depth], words);
    }
    std::printf("memory: %zu bytes\n", vocabulary.memory_bytes());
    std::printf("checksum: %s\n", identity);
  } catch (const hbrb::Error& e) {
    std::fprintf(stderr, "hbrb_inspect: error (%s): %s\n", hbrb::ErrorCodeName(e.code()), e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hbrb_inspect: error: %s: %s\n", path.c_str(), e.what());
    return 1;
  }
  return 0;
}
