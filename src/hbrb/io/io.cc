// Format detection, dispatch and file access for vocabulary files.
#include "hbrb/io/io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

#include "hbrb/core/dbow2_order.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace io_internal {

void ThrowCorrupt(const std::string& source, const std::string& where, const std::string& what) {
  throw Error(ErrorCode::kCorrupt, source + ": " + where + ": " + what);
}

void SetHeader(long long k, long long L, long long scoring, long long weighting,
               const std::string& source, const std::string& where, int max_k, TreeSpec* spec) {
  auto check = [&](long long value, long long low, long long high, const char* name) {
    if (value < low || value > high) {
      ThrowCorrupt(source, where,
                   std::string(name) + " is " + std::to_string(value) + ", expected " +
                       std::to_string(low) + ".." + std::to_string(high));
    }
  };
  check(k, 0, max_k, "k");
  check(L, kMinDepth, kMaxDepth, "L");
  check(scoring, 0, kMaxScoringType, "scoring type");
  check(weighting, 0, kMaxWeightingType, "weighting type");
  spec->k = static_cast<int>(k);
  spec->L = static_cast<int>(L);
  spec->scoring = static_cast<ScoringType>(scoring);
  spec->weighting = static_cast<WeightingType>(weighting);
}

void CheckOrbSlamShape(const Vocabulary& vocabulary, const char* format) {
  if (vocabulary.k() > kOrbSlamMaxBranching || vocabulary.L() > kOrbSlamMaxDepth) {
    throw Error(ErrorCode::kInvalidArgument,
                std::string(format) + ": k = " + std::to_string(vocabulary.k()) + ", L = " +
                    std::to_string(vocabulary.L()) + " cannot be written: ORB-SLAM's loader " +
                    "accepts k up to " + std::to_string(kOrbSlamMaxBranching) + " and L up to " +
                    std::to_string(kOrbSlamMaxDepth) + " (write the native format instead)");
  }
}

bool IsGzip(const std::uint8_t* data, std::size_t size) {
  return size >= 2 && data[0] == 0x1f && data[1] == 0x8b;
}

std::vector<std::uint8_t> Gunzip(const std::uint8_t* data, std::size_t size,
                                 const std::string& source) {
  // A limit against decompression bombs; real vocabularies are far smaller.
  constexpr std::size_t kMaxInflated = std::size_t{1} << 30;
  std::vector<std::uint8_t> out;
  out.resize(std::max<std::size_t>(size * 4, std::size_t{1} << 16));
  z_stream stream{};
  if (inflateInit2(&stream, 16 + MAX_WBITS) != Z_OK) {
    throw Error(ErrorCode::kInternal, source + ": cannot initialise zlib");
  }
  std::size_t consumed = 0;
  std::size_t produced = 0;
  int status = Z_OK;
  while (true) {
    if (produced == out.size()) {
      if (out.size() >= kMaxInflated) {
        inflateEnd(&stream);
        throw Error(ErrorCode::kResourceExhausted, source + ": gzip content larger than " +
                                                       std::to_string(kMaxInflated) + " bytes");
      }
      out.resize(std::min(out.size() * 2, kMaxInflated));
    }
    constexpr std::size_t kChunk = std::size_t{1} << 30;
    std::size_t in_now = std::min(size - consumed, kChunk);
    std::size_t out_now = std::min(out.size() - produced, kChunk);
    stream.next_in = const_cast<Bytef*>(data + consumed);
    stream.avail_in = static_cast<uInt>(in_now);
    stream.next_out = out.data() + produced;
    stream.avail_out = static_cast<uInt>(out_now);
    status = inflate(&stream, Z_NO_FLUSH);
    consumed += in_now - stream.avail_in;
    produced += out_now - stream.avail_out;
    if (status == Z_STREAM_END) {
      // Skip padding zeros, then continue with a further gzip member if any.
      while (consumed < size && data[consumed] == 0) ++consumed;
      if (consumed == size) break;
      if (!IsGzip(data + consumed, size - consumed)) {
        inflateEnd(&stream);
        ThrowCorruptAt(source, consumed, "trailing bytes after the gzip stream");
      }
      inflateReset(&stream);
      continue;
    }
    if (status == Z_BUF_ERROR && consumed == size && produced < out.size()) {
      inflateEnd(&stream);
      ThrowCorruptAt(source, consumed, "gzip stream truncated");
    }
    if (status != Z_OK && status != Z_BUF_ERROR) {
      std::string message = stream.msg != nullptr ? stream.msg : "inflate failed";
      inflateEnd(&stream);
      ThrowCorruptAt(source, consumed, "bad gzip data: " + message);
    }
  }
  inflateEnd(&stream);
  out.resize(produced);
  return out;
}

std::vector<std::uint8_t> Gzip(const std::uint8_t* data, std::size_t size) {
  z_stream stream{};
  // Window bits 16 + 15: a gzip wrapper with no name and mtime 0, so equal
  // input gives equal bytes.
  if (deflateInit2(&stream, Z_BEST_COMPRESSION, Z_DEFLATED, 16 + MAX_WBITS, 9,
                   Z_DEFAULT_STRATEGY) != Z_OK) {
    throw Error(ErrorCode::kInternal, "cannot initialise zlib for compression");
  }
  std::vector<std::uint8_t> out(deflateBound(&stream, static_cast<uLong>(size)) + 64);
  std::size_t consumed = 0;
  std::size_t produced = 0;
  int status = Z_OK;
  constexpr std::size_t kChunk = std::size_t{1} << 30;
  while (status != Z_STREAM_END) {
    if (produced == out.size()) out.resize(out.size() * 2);
    const std::size_t in_now = std::min(size - consumed, kChunk);
    const std::size_t out_now = std::min(out.size() - produced, kChunk);
    stream.next_in = const_cast<Bytef*>(data + consumed);
    stream.avail_in = static_cast<uInt>(in_now);
    stream.next_out = out.data() + produced;
    stream.avail_out = static_cast<uInt>(out_now);
    status = deflate(&stream, consumed + in_now == size ? Z_FINISH : Z_NO_FLUSH);
    consumed += in_now - stream.avail_in;
    produced += out_now - stream.avail_out;
    if (status != Z_OK && status != Z_STREAM_END && status != Z_BUF_ERROR) {
      deflateEnd(&stream);
      throw Error(ErrorCode::kInternal, "gzip compression failed");
    }
  }
  deflateEnd(&stream);
  out.resize(produced);
  return out;
}

bool IsInDbow2Order(const TreeSpec& spec) {
  std::vector<std::uint32_t> position_of(spec.nodes.size() + 1, 0);
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    position_of[spec.nodes[i].id] = static_cast<std::uint32_t>(i + 1);
  }
  std::vector<std::uint32_t> parent(spec.nodes.size() + 1, 0);
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    parent[i + 1] = position_of[spec.nodes[i].parent];
  }
  const std::vector<NodeId> ids = Dbow2NodeIds(parent);
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    if (ids[i + 1] != spec.nodes[i].id) return false;
  }
  return true;
}

TreeChildren ChildrenOf(const TreeSpec& spec) {
  TreeChildren tree;
  const std::size_t n = spec.nodes.size();
  tree.begin.assign(n + 2, 0);
  for (const NodeRecord& node : spec.nodes) ++tree.begin[node.parent + 1];
  for (std::size_t i = 1; i < tree.begin.size(); ++i) tree.begin[i] += tree.begin[i - 1];
  tree.index.resize(n);
  std::vector<std::uint32_t> next(tree.begin.begin(), tree.begin.end() - 1);
  for (std::size_t i = 0; i < n; ++i) {
    tree.index[next[spec.nodes[i].parent]++] = static_cast<std::uint32_t>(i);
  }
  return tree;
}

}  // namespace io_internal

namespace {

using io_internal::ThrowCorrupt;

// The native file starts with these bytes (magic of Vocabulary::NativeImage).
constexpr std::string_view kNativeMagic("HBRBVOC\0", 8);
constexpr std::uint64_t kDbow3Magic = 88877711233ull;
constexpr std::uint64_t kFbowMagic = 55824124ull;
constexpr std::uint32_t kOrbSlamBinaryRecordSize = 41;

constexpr VocabularyFormat kAllFormats[] = {
    VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText, VocabularyFormat::kOrbSlamBinary,
    VocabularyFormat::kYaml,   VocabularyFormat::kFbow,        VocabularyFormat::kDbow3};

bool EndsWithNoCase(const std::string& text, std::string_view suffix) {
  if (text.size() < suffix.size()) return false;
  for (std::size_t i = 0; i < suffix.size(); ++i) {
    const char c = text[text.size() - suffix.size() + i];
    if (std::tolower(static_cast<unsigned char>(c)) != suffix[i]) return false;
  }
  return true;
}

bool StartsWith(const std::uint8_t* data, std::size_t size, std::string_view prefix) {
  return size >= prefix.size() && std::memcmp(data, prefix.data(), prefix.size()) == 0;
}

bool LooksLikeYaml(const std::uint8_t* data, std::size_t size) {
  std::size_t i = 0;
  if (size >= 3 && data[0] == 0xef && data[1] == 0xbb && data[2] == 0xbf) i = 3;  // BOM.
  while (i < size && std::isspace(data[i])) ++i;
  return StartsWith(data + i, size - i, "%YAML") || StartsWith(data + i, size - i, "---") ||
         StartsWith(data + i, size - i, "vocabulary:");
}

// The ORB-SLAM text header: four decimal integers on the first non-blank line.
bool LooksLikeOrbSlamText(const std::uint8_t* data, std::size_t size) {
  std::size_t i = 0;
  while (i < size && (data[i] == '\n' || data[i] == '\r' || data[i] == ' ' || data[i] == '\t')) {
    ++i;
  }
  int numbers = 0;
  while (i < size && data[i] != '\n') {
    if (data[i] == ' ' || data[i] == '\t' || data[i] == '\r') {
      ++i;
      continue;
    }
    if (data[i] == '-') ++i;
    if (i >= size || !std::isdigit(data[i])) return false;
    while (i < size && std::isdigit(data[i])) ++i;
    ++numbers;
  }
  // A header cut by the detection window still counts when it started well.
  return numbers == 4 || (i == size && numbers >= 1);
}

LoadedVocabulary ParseAny(const std::uint8_t* data, std::size_t size, const std::string& source,
                          AlignedBuffer* owned, bool allow_gzip) {
  VocabularyFormat format = DetectFormat(data, size, source);
  if (format == VocabularyFormat::kYaml && allow_gzip && io_internal::IsGzip(data, size)) {
    // A gzipped file of any format: inflate and look again.
    std::vector<std::uint8_t> inflated = io_internal::Gunzip(data, size, source);
    LoadedVocabulary loaded = ParseAny(inflated.data(), inflated.size(), source, nullptr, false);
    loaded.gzipped = true;
    return loaded;
  }
  LoadedVocabulary loaded;
  loaded.format = format;
  if (format == VocabularyFormat::kNative) {
    AlignedBuffer buffer;
    if (owned != nullptr) {
      buffer = std::move(*owned);
    } else {
      buffer = AlignedBuffer(size);
      if (size > 0) std::memcpy(buffer.data(), data, size);
    }
    loaded.vocabulary = Vocabulary::FromNativeImage(std::move(buffer), source);
    return loaded;
  }
  TreeSpec spec;
  switch (format) {
    case VocabularyFormat::kOrbSlamText:
      spec = ReadOrbSlamText(std::string_view(reinterpret_cast<const char*>(data), size), source);
      break;
    case VocabularyFormat::kOrbSlamBinary:
      spec = ReadOrbSlamBinary(data, size, source);
      break;
    case VocabularyFormat::kYaml:
      spec = ReadYaml(data, size, source);
      break;
    case VocabularyFormat::kFbow:
      spec = ReadFbow(data, size, source);
      break;
    case VocabularyFormat::kDbow3:
      spec = ReadDbow3(data, size, source);
      break;
    case VocabularyFormat::kNative:
      break;
  }
  loaded.vocabulary = Vocabulary::FromSpec(spec, source);
  return loaded;
}

}  // namespace

const char* FormatName(VocabularyFormat format) {
  switch (format) {
    case VocabularyFormat::kNative:
      return "native";
    case VocabularyFormat::kOrbSlamText:
      return "orbslam-txt";
    case VocabularyFormat::kOrbSlamBinary:
      return "orbslam-bin";
    case VocabularyFormat::kYaml:
      return "yaml";
    case VocabularyFormat::kFbow:
      return "fbow";
    case VocabularyFormat::kDbow3:
      return "dbow3";
  }
  return "unknown";
}

VocabularyFormat ParseWritableFormat(const std::string& name) {
  for (VocabularyFormat format : kAllFormats) {
    if (name == FormatName(format)) return format;
  }
  throw Error(ErrorCode::kInvalidArgument, "unknown output format '" + name +
                                               "' (expected native, orbslam-txt, orbslam-bin, "
                                               "yaml, fbow or dbow3)");
}

bool IsGzipPath(const std::string& path) { return EndsWithNoCase(path, ".gz"); }

const char* WritableFormatsHelp() {
  return ".hbrb native, .txt orbslam-txt, .bin orbslam-bin, .yml or .yaml yaml (DBoW2/DBoW3), "
         ".fbow fbow, .dbow3 dbow3; any of them + .gz for gzip";
}

VocabularyFormat FormatFromExtension(const std::string& path) {
  const std::string name = IsGzipPath(path) ? path.substr(0, path.size() - 3) : path;
  if (EndsWithNoCase(name, ".hbrb")) return VocabularyFormat::kNative;
  if (EndsWithNoCase(name, ".txt")) return VocabularyFormat::kOrbSlamText;
  if (EndsWithNoCase(name, ".bin")) return VocabularyFormat::kOrbSlamBinary;
  if (EndsWithNoCase(name, ".yml") || EndsWithNoCase(name, ".yaml")) {
    return VocabularyFormat::kYaml;
  }
  if (EndsWithNoCase(name, ".fbow")) return VocabularyFormat::kFbow;
  if (EndsWithNoCase(name, ".dbow3")) return VocabularyFormat::kDbow3;
  throw Error(ErrorCode::kInvalidArgument, "cannot tell the output format from the name '" + path +
                                               "' (expected " + WritableFormatsHelp() + ")");
}

VocabularyFormat DetectFormat(const std::uint8_t* head, std::size_t size,
                              const std::string& source) {
  if (size == 0) ThrowCorrupt(source, "offset 0", "empty file");
  if (StartsWith(head, size, kNativeMagic)) return VocabularyFormat::kNative;
  if (io_internal::IsGzip(head, size)) return VocabularyFormat::kYaml;
  if (size >= 8) {
    std::uint64_t magic = LoadLittleEndian<std::uint64_t>(head);
    if (magic == kDbow3Magic) return VocabularyFormat::kDbow3;
    if (magic == kFbowMagic) return VocabularyFormat::kFbow;
    if (LoadLittleEndian<std::uint32_t>(head + 4) == kOrbSlamBinaryRecordSize) {
      return VocabularyFormat::kOrbSlamBinary;
    }
  }
  if (LooksLikeYaml(head, size)) return VocabularyFormat::kYaml;
  if (LooksLikeOrbSlamText(head, size)) return VocabularyFormat::kOrbSlamText;
  ThrowCorrupt(source, "offset 0",
               "not a vocabulary file of any known format (native, ORB-SLAM text or binary, "
               "DBoW2/DBoW3 YAML, FBoW, DBoW3)");
}

LoadedVocabulary ParseVocabulary(const std::uint8_t* data, std::size_t size,
                                 const std::string& source) {
  return ParseAny(data, size, source, nullptr, true);
}

LoadedVocabulary LoadVocabulary(const std::string& path) {
  AlignedBuffer file = ReadFileAligned(path);
  const std::uint8_t* data = file.data();
  std::size_t size = file.size();
  return ParseAny(data, size, path, &file, true);
}

namespace {

std::vector<std::uint8_t> SerializePlain(const Vocabulary& vocabulary, VocabularyFormat format) {
  auto from_text = [](const std::string& text) {
    return std::vector<std::uint8_t>(text.begin(), text.end());
  };
  switch (format) {
    case VocabularyFormat::kNative:
      return vocabulary.NativeImage();
    case VocabularyFormat::kOrbSlamText:
      return from_text(WriteOrbSlamText(vocabulary));
    case VocabularyFormat::kOrbSlamBinary:
      return WriteOrbSlamBinary(vocabulary);
    case VocabularyFormat::kYaml:
      return from_text(WriteYaml(vocabulary));
    case VocabularyFormat::kFbow:
      return WriteFbow(vocabulary);
    case VocabularyFormat::kDbow3:
      return WriteDbow3(vocabulary);
  }
  throw Error(ErrorCode::kInvalidArgument,
              "format " + std::to_string(static_cast<int>(format)) + " does not exist");
}

}  // namespace

std::vector<std::uint8_t> SerializeVocabulary(const Vocabulary& vocabulary, VocabularyFormat format,
                                              bool gzip) {
  std::vector<std::uint8_t> bytes = SerializePlain(vocabulary, format);
  return gzip ? io_internal::Gzip(bytes.data(), bytes.size()) : bytes;
}

bool WritingRenumbers(const Vocabulary& vocabulary, VocabularyFormat format) {
  switch (format) {
    case VocabularyFormat::kOrbSlamText:
    case VocabularyFormat::kOrbSlamBinary:
      return !IsOrbSlamOrdered(vocabulary.ToSpec());
    case VocabularyFormat::kFbow:
      return !io_internal::IsInDbow2Order(vocabulary.ToSpec());
    default:
      return false;
  }
}

void SaveVocabulary(const Vocabulary& vocabulary, const std::string& path,
                    VocabularyFormat format) {
  std::vector<std::uint8_t> bytes = SerializeVocabulary(vocabulary, format, IsGzipPath(path));
  WriteFileAtomically(path, bytes.data(), bytes.size(), FileAccess::kUmask);
}

}  // namespace hbrb
