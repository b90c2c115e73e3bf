#include "hbrb/server/database_registry.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "hbrb/util/error.h"

namespace hbrb::server {
namespace {
constexpr const char* kSnapshotExtension = ".hbrbdb";
}  // namespace

DatabaseRegistry::DatabaseRegistry(std::string data_dir, DurabilityOptions durability)
    : data_dir_(std::move(data_dir)), durability_(durability) {}

DatabaseRegistry::~DatabaseRegistry() { Release(); }

void DatabaseRegistry::Release() {
  std::lock_guard lock(mutex_);
  // Marked so that a call still holding one cannot write after the unlock.
  for (auto& [name, slot] : databases_) {
    if (slot.durable) slot.durable->MarkDropped();
  }
  databases_.clear();
  if (lock_fd_ >= 0) ::close(lock_fd_);
  lock_fd_ = -1;
}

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
  // Held across the file writes: a create and a drop of one name never interleave.
  std::lock_guard lock(mutex_);
  if (databases_.count(name) != 0) {
    throw Error(ErrorCode::kAlreadyExists, "database '" + name + "' already exists");
  }
  Slot slot;
  if (data_dir_.empty()) {
    slot.database = std::make_shared<Database>(vocabulary_checksum, scoring);
  } else {
    slot.durable =
        DurableDatabase::Create(data_dir_, name, vocabulary_checksum, scoring, durability_);
    slot.database = slot.durable->database();
  }
  auto database = slot.database;
  databases_.emplace(name, std::move(slot));
  return database;
}

void DatabaseRegistry::Drop(const std::string& name) {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + name + "' does not exist");
  }
  if (it->second.durable) it->second.durable->MarkDropped();
  if (!data_dir_.empty()) DurableDatabase::Remove(data_dir_, name);
  databases_.erase(it);
}

std::shared_ptr<Database> DatabaseRegistry::Get(const std::string& name) const {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + name + "' does not exist");
  }
  if (!it->second.database) {
    throw Error(ErrorCode::kDataLoss,
                "database '" + name + "' is unavailable: it failed recovery: " + it->second.error);
  }
  return it->second.database;
}

std::vector<std::pair<std::string, std::shared_ptr<Database>>> DatabaseRegistry::List() const {
  std::lock_guard lock(mutex_);
  std::vector<std::pair<std::string, std::shared_ptr<Database>>> available;
  for (const auto& [name, slot] : databases_) {
    if (slot.database) available.emplace_back(name, slot.database);
  }
  return available;
}

std::vector<std::pair<std::string, std::string>> DatabaseRegistry::Unavailable() const {
  std::lock_guard lock(mutex_);
  std::vector<std::pair<std::string, std::string>> unavailable;
  for (const auto& [name, slot] : databases_) {
    if (!slot.database) unavailable.emplace_back(name, slot.error);
  }
  return unavailable;
}

std::vector<DatabaseRecoveryOutcome> DatabaseRegistry::Recover() {
  namespace fs = std::filesystem;
  std::vector<DatabaseRecoveryOutcome> outcomes;
  if (data_dir_.empty()) return outcomes;
  std::error_code ec;
  fs::create_directories(data_dir_, ec);
  if (ec) throw Error(ErrorCode::kIo, data_dir_ + ": cannot create directory: " + ec.message());
  if (lock_fd_ < 0) {
    const std::string lock_path = (fs::path(data_dir_) / "LOCK").string();
    const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) {
      throw Error(ErrorCode::kIo, lock_path + ": cannot open: " + std::strerror(errno));
    }
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int error_number = errno;
      ::close(fd);
      if (error_number == EWOULDBLOCK) {
        throw Error(ErrorCode::kFailedPrecondition,
                    data_dir_ + ": in use by another server (" + lock_path + " is locked)");
      }
      throw Error(ErrorCode::kIo, lock_path + ": cannot lock: " + std::strerror(error_number));
    }
    lock_fd_ = fd;
  }
  std::vector<std::string> names;
  for (const auto& file : fs::directory_iterator(data_dir_, ec)) {
    const std::string filename = file.path().filename().string();
    if (filename.find(std::string(kSnapshotExtension) + ".tmp.") != std::string::npos) {
      // A snapshot a crash interrupted before its rename: never part of a database.
      std::error_code ignored;
      fs::remove(file.path(), ignored);
      continue;
    }
    if (file.path().extension() != kSnapshotExtension) continue;
    names.push_back(file.path().stem().string());
  }
  if (ec) throw Error(ErrorCode::kIo, data_dir_ + ": cannot list directory: " + ec.message());
  std::sort(names.begin(), names.end());
  for (const std::string& name : names) {
    DatabaseRecoveryOutcome outcome;
    outcome.name = name;
    Slot slot;
    try {
      ValidateName(name);
      slot.durable = DurableDatabase::Open(data_dir_, name, durability_, &outcome.recovery);
      slot.database = slot.durable->database();
      outcome.recovered = true;
    } catch (const Error& e) {
      outcome.error = e.what();
      slot.error = e.what();
    }
    std::lock_guard lock(mutex_);
    databases_[name] = std::move(slot);
    outcomes.push_back(std::move(outcome));
  }
  return outcomes;
}

std::vector<std::string> DatabaseRegistry::CompactAll() {
  std::vector<std::pair<std::string, std::shared_ptr<DurableDatabase>>> durable;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [name, slot] : databases_) {
      if (slot.durable) durable.emplace_back(name, slot.durable);
    }
  }
  std::vector<std::string> errors;
  for (const auto& [name, database] : durable) {
    try {
      database->Compact();
    } catch (const Error& e) {
      errors.push_back("database '" + name + "': " + e.what());
    }
  }
  return errors;
}

}  // namespace hbrb::server
