#include "hbrb_server/database_registry.h"

#include <filesystem>

#include "hbrb/error.h"
#include "hbrb/io.h"

namespace hbrb::server {
namespace {
constexpr const char* kSnapshotExtension = ".hbrbdb";
}  // namespace

void DatabaseRegistry::ValidateName(const std::string& name) {
  bool ok = !name.empty() && name.size() <= 128 && name[0] != '.';
  for (char c : name) {
    ok = ok && (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.');
  }
  if (!ok) {
    throw Error(ErrorCode::kInvalidArgument,
                "database name '" + name +
                    "': use 1-128 characters of A-Z a-z 0-9 _ . - (not starting with '.')");
  }
}

std::shared_ptr<Database> DatabaseRegistry::Create(const std::string& name,
                                                   std::uint32_t vocabulary_checksum,
                                                   ScoringType scoring) {
  ValidateName(name);
  std::lock_guard lock(mutex_);
  auto [it, inserted] = databases_.emplace(name, nullptr);
  if (!inserted) {
    throw Error(ErrorCode::kAlreadyExists, "database '" + name + "' already exists");
  }
  it->second = std::make_shared<Database>(vocabulary_checksum, scoring);
  return it->second;
}

void DatabaseRegistry::Drop(const std::string& name) {
  std::lock_guard lock(mutex_);
  if (databases_.erase(name) == 0) {
    throw Error(ErrorCode::kNotFound, "database '" + name + "' does not exist");
  }
}

std::shared_ptr<Database> DatabaseRegistry::Get(const std::string& name) const {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + name + "' does not exist");
  }
  return it->second;
}

std::vector<std::pair<std::string, std::shared_ptr<Database>>> DatabaseRegistry::List() const {
  std::lock_guard lock(mutex_);
  return {databases_.begin(), databases_.end()};
}

void DatabaseRegistry::SaveSnapshots(const std::string& dir) const {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(ErrorCode::kIo, dir + ": cannot create directory: " + ec.message());
  const auto databases = List();
  for (const auto& [name, database] : databases) {
    const std::vector<std::uint8_t> bytes = database->Serialize();
    WriteFileAtomically((fs::path(dir) / (name + kSnapshotExtension)).string(), bytes.data(),
                        bytes.size());
  }
  for (const auto& file : fs::directory_iterator(dir, ec)) {
    if (file.path().extension() != kSnapshotExtension) continue;
    const std::string name = file.path().stem().string();
    std::lock_guard lock(mutex_);
    if (databases_.count(name) == 0) fs::remove(file.path(), ec);
  }
}

std::size_t DatabaseRegistry::LoadSnapshots(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return 0;
  std::size_t loaded = 0;
  for (const auto& file : fs::directory_iterator(dir)) {
    if (file.path().extension() != kSnapshotExtension) continue;
    const std::string name = file.path().stem().string();
    ValidateName(name);
    const std::vector<std::uint8_t> bytes = ReadFileBytes(file.path().string());
    auto database = Database::Deserialize(bytes.data(), bytes.size(), file.path().string());
    std::lock_guard lock(mutex_);
    databases_[name] = std::shared_ptr<Database>(std::move(database));
    ++loaded;
  }
  return loaded;
}

}  // namespace hbrb::server
