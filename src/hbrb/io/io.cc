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

}  // namespace io_internal

namespace {

using io_internal::ThrowCorrupt;

// The native file starts with these bytes (magic of Vocabulary::NativeImage).
constexpr std::string_view kNativeMagic("HBRBVOC\0", 8);
constexpr std::uint64_t kDbow3Magic = 88877711233ull;
constexpr std::uint64_t kFbowMagic = 55824124ull;
constexpr std::uint32_t kOrbSlamBinaryRecordSize = 41;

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
    return ParseAny(inflated.data(), inflated.size(), source, nullptr, false);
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
  if (name == "native") return VocabularyFormat::kNative;
  if (name == "orbslam-txt") return VocabularyFormat::kOrbSlamText;
  if (name == "orbslam-bin") return VocabularyFormat::kOrbSlamBinary;
  throw Error(ErrorCode::kInvalidArgument,
              "unknown output format '" + name + "' (expected native, orbslam-txt or orbslam-bin)");
}

VocabularyFormat FormatFromExtension(const std::string& path) {
  auto ends_with = [&](std::string_view suffix) {
    if (path.size() < suffix.size()) return false;
    for (std::size_t i = 0; i < suffix.size(); ++i) {
      char c = path[path.size() - suffix.size() + i];
      if (std::tolower(static_cast<unsigned char>(c)) != suffix[i]) return false;
    }
    return true;
  };
  if (ends_with(".hbrb")) return VocabularyFormat::kNative;
  if (ends_with(".txt")) return VocabularyFormat::kOrbSlamText;
  if (ends_with(".bin")) return VocabularyFormat::kOrbSlamBinary;
  throw Error(ErrorCode::kInvalidArgument,
              "cannot tell the output format from the name '" + path +
                  "' (expected .hbrb native, .txt orbslam-txt or .bin orbslam-bin)");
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

std::vector<std::uint8_t> SerializeVocabulary(const Vocabulary& vocabulary,
                                              VocabularyFormat format) {
  switch (format) {
    case VocabularyFormat::kNative:
      return vocabulary.NativeImage();
    case VocabularyFormat::kOrbSlamText: {
      std::string text = WriteOrbSlamText(vocabulary);
      return std::vector<std::uint8_t>(text.begin(), text.end());
    }
    case VocabularyFormat::kOrbSlamBinary:
      return WriteOrbSlamBinary(vocabulary);
    default:
      break;
  }
  throw Error(ErrorCode::kInvalidArgument,
              std::string("format ") + FormatName(format) +
                  " cannot be written (expected native, orbslam-txt or orbslam-bin)");
}

void SaveVocabulary(const Vocabulary& vocabulary, const std::string& path,
                    VocabularyFormat format) {
  std::vector<std::uint8_t> bytes = SerializeVocabulary(vocabulary, format);
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

}  // namespace hbrb
