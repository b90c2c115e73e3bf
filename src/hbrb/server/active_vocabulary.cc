#include "hbrb/server/active_vocabulary.h"

#include <cstdio>
#include <filesystem>
#include <regex>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/util/error.h"
#include "hbrb/util/files.h"

namespace hbrb::server {
namespace {

namespace fs = std::filesystem;
constexpr const char* kRecordName = "ACTIVE_VOCABULARY";
constexpr const char* kDirectoryName = "vocabularies";

}  // namespace

std::string PersistActiveVocabulary(const std::string& data_dir, const Vocabulary& vocabulary) {
  const fs::path directory = fs::path(data_dir) / kDirectoryName;
  std::error_code ec;
  if (fs::create_directories(directory, ec)) {
    fs::permissions(directory, fs::perms::owner_all, ec);
    SyncDirectoryOf(directory.string());
  }
  if (ec) throw Error(ErrorCode::kIo, directory.string() + ": cannot create: " + ec.message());
  char name[32];
  std::snprintf(name, sizeof(name), "%08x.hbrb", vocabulary.checksum());
  const fs::path file = directory / name;
  const std::vector<std::uint8_t> bytes =
      SerializeVocabulary(vocabulary, VocabularyFormat::kNative);
  WriteFileAtomically(file.string(), bytes.data(), bytes.size());
  const std::string record = std::string(kDirectoryName) + "/" + name + "\n";
  WriteFileAtomically((fs::path(data_dir) / kRecordName).string(), record.data(), record.size());
  return file.string();
}

std::optional<std::string> ActiveVocabularyFile(const std::string& data_dir) {
  if (data_dir.empty()) return std::nullopt;
  const fs::path record_path = fs::path(data_dir) / kRecordName;
  std::error_code ec;
  if (!fs::exists(record_path, ec)) return std::nullopt;
  const std::vector<std::uint8_t> bytes = ReadFileBytes(record_path.string());
  std::string line(bytes.begin(), bytes.end());
  while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
  static const std::regex kLine(R"(^vocabularies/[0-9a-f]{8}\.hbrb$)");
  if (!std::regex_match(line, kLine)) {
    throw Error(ErrorCode::kCorrupt,
                record_path.string() + ": does not name a file vocabularies/<checksum>.hbrb");
  }
  return (fs::path(data_dir) / line).string();
}

}  // namespace hbrb::server
