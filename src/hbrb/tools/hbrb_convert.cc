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
      "Reads the vocabulary IN (native, ORB-SLAM text or binary, DBoW2/DBoW3 YAML,\n"
      "FBoW, DBoW3, any of them gzipped; recognised by content) and writes it to OUT.",
      "hbrb_convert");
  app.formatter(
      std::make_shared<hbrb::tools::UsageFormatter>("usage: hbrb_convert IN OUT [--to FORMAT]"));
  app.set_version_flag("--version", std::string("hbrb_convert ") + HBRB_VERSION);
  app.add_option("IN", in, "vocabulary to read")->required();
  app.add_option("OUT", out, "file to write")->required()->check(hbrb::tools::WritableFile());
  app.add_option("--to", format_name,
                 "native, orbslam-txt, orbslam-bin, yaml, fbow or dbow3. Without it the\n"
                 "format follows OUT's extension: .hbrb native, .txt orbslam-txt,\n"
                 ".bin orbslam-bin, .yml/.yaml yaml (DBoW2/DBoW3), .fbow fbow,\n"
                 ".dbow3 dbow3; OUT ending in .gz is written gzip-compressed")
      ->check(CLI::IsMember({"native", "orbslam-txt", "orbslam-bin", "yaml", "fbow", "dbow3"}));
  app.footer(
      "Prints the identity of IN and of OUT as read back (docs/formats.md, section\n"
      "2.6): equal unless OUT's format renumbers the tree. The ORB-SLAM formats and\n"
      "FBoW number nodes by file position; a tree whose ids do not follow DBoW2's\n"
      "order is renumbered (reported on stdout). FBoW holds only L1 / TF-IDF trees.\n"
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
    const bool renumbered = hbrb::WritingRenumbers(vocabulary, format);
    hbrb::SaveVocabulary(vocabulary, out, format);
    // The identity of what was written, from the file itself.
    const hbrb::LoadedVocabulary written = hbrb::LoadVocabulary(out);
    auto describe = [](const hbrb::LoadedVocabulary& v) {
      return std::string(hbrb::FormatName(v.format)) + (v.gzipped ? ", gzip" : "");
    };
    std::printf("%s (%s, identity %08x) -> %s (%s, identity %08x): %zu nodes, %zu words\n",
                in.c_str(), describe(loaded).c_str(), vocabulary.checksum(), out.c_str(),
                describe(written).c_str(), written.vocabulary->checksum(), vocabulary.num_nodes(),
                vocabulary.num_words());
    if (renumbered) {
      std::printf("note: node and word ids renumbered into DBoW2 order for %s\n",
                  hbrb::FormatName(format));
    } else if (written.vocabulary->checksum() != vocabulary.checksum()) {
      std::printf("note: the identity changed\n");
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
