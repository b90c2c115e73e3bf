// hbrb_convert: converts a vocabulary file of any readable format into one of
// the writable formats.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <iostream>
#include <string>

#include "hbrb/eval/loop_eval_command.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

int main(int argc, char** argv) {
  std::string in;
  std::string out;
  std::string format_name;
  CLI::App app(
      "Reads the vocabulary IN (native, ORB-SLAM text or binary, DBoW2/DBoW3 YAML\n"
      "(.yml, .yml.gz), FBoW, DBoW3; recognised by content) and writes it to OUT.",
      "hbrb_convert");
  app.formatter(
      std::make_shared<hbrb::tools::UsageFormatter>("usage: hbrb_convert IN OUT [--to FORMAT]"));
  app.set_version_flag("--version", std::string("hbrb_convert ") + HBRB_VERSION);
  app.add_option("IN", in, "vocabulary to read")->required();
  app.add_option("OUT", out, "file to write")->required()->check(hbrb::tools::WritableFile());
  app.add_option("--to", format_name,
                 "native, orbslam-txt or orbslam-bin. Without it the format follows OUT's\n"
                 "extension: .hbrb native, .txt orbslam-txt, .bin orbslam-bin")
      ->check(CLI::IsMember({"native", "orbslam-txt", "orbslam-bin"}));
  app.footer(
      "The ORB-SLAM formats number nodes by file position and words by leaf order;\n"
      "a tree whose ids do not follow that order is renumbered into DBoW2's order\n"
      "(reported on stdout). ORB-SLAM text keeps 6 significant digits of weights.\n"
      "Exit status: 0 success, 1 unreadable or unwritable file, 2 bad usage.");
  if (const int code = hbrb::tools::ParseCli(app, argc, argv); code >= 0) return code;

  hbrb::VocabularyFormat format;
  try {
    format = format_name.empty() ? hbrb::FormatFromExtension(out)
                                 : hbrb::ParseWritableFormat(format_name);
  } catch (const hbrb::Error& e) {
    return hbrb::tools::CliUsageError(app, std::string(e.what()) + " (or give --to)");
  }
  try {
    hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(in);
    const hbrb::Vocabulary& vocabulary = *loaded.vocabulary;
    bool renumbered = false;
    if (format != hbrb::VocabularyFormat::kNative) {
      renumbered = !hbrb::IsOrbSlamOrdered(vocabulary.ToSpec());
    }
    hbrb::SaveVocabulary(vocabulary, out, format);
    std::printf("%s (%s) -> %s (%s): %zu nodes, %zu words, checksum %08x\n", in.c_str(),
                hbrb::FormatName(loaded.format), out.c_str(), hbrb::FormatName(format),
                vocabulary.num_nodes(), vocabulary.num_words(), vocabulary.checksum());
    if (renumbered) {
      std::printf("note: node and word ids renumbered into DBoW2 order for %s\n",
                  hbrb::FormatName(format));
    }
  } catch (const hbrb::Error& e) {
    std::fprintf(stderr, "hbrb_convert: error (%s): %s\n", hbrb::ErrorCodeName(e.code()), e.what());
    return e.code() == hbrb::ErrorCode::kInvalidArgument ? 2 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hbrb_convert: error: %s: %s\n", in.c_str(), e.what());
    return 1;
  }
  return 0;
}
