// hbrb_convert: converts a vocabulary file of any readable format into one of
// the writable formats.
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

namespace {

constexpr char kUsage[] =
    "usage: hbrb_convert IN OUT [--to FORMAT]\n"
    "\n"
    "Reads the vocabulary IN (native, ORB-SLAM text or binary, DBoW2/DBoW3 YAML\n"
    "(.yml, .yml.gz), FBoW, DBoW3; recognised by content) and writes it to OUT.\n"
    "\n"
    "  --to FORMAT  native, orbslam-txt or orbslam-bin. Without it the format\n"
    "               follows OUT's extension: .txt orbslam-txt, .bin orbslam-bin,\n"
    "               anything else native.\n"
    "  --help       this text.\n"
    "\n"
    "The ORB-SLAM formats number nodes by file position and words by leaf order;\n"
    "a tree whose ids do not follow that order is renumbered into DBoW2's order\n"
    "(reported on stdout). ORB-SLAM text keeps 6 significant digits of weights.\n"
    "Exit status: 0 success, 1 unreadable or unwritable file, 2 bad usage.\n";

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> positional;
  std::string format_name;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--to") {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "hbrb_convert: --to needs a format\n%s", kUsage);
        return 2;
      }
      format_name = argv[++i];
    } else if (arg.rfind("--to=", 0) == 0) {
      format_name = arg.substr(5);
    } else if (arg.size() > 1 && arg[0] == '-') {
      std::fprintf(stderr, "hbrb_convert: unknown option %s\n%s", arg.c_str(), kUsage);
      return 2;
    } else {
      positional.push_back(arg);
    }
  }
  if (positional.size() != 2) {
    std::fprintf(stderr, "hbrb_convert: expected IN and OUT\n%s", kUsage);
    return 2;
  }
  const std::string& in = positional[0];
  const std::string& out = positional[1];
  try {
    hbrb::VocabularyFormat format = format_name.empty() ? hbrb::FormatFromExtension(out)
                                                        : hbrb::ParseWritableFormat(format_name);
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
