#include "hbrb/server/database_registry.h"

#include <spdlog/spdlog.h>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <regex>

#include "hbrb/rpc/convert.h"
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

bool DatabaseRegistry::IsInterruptedSnapshot(const std::string& filename) {
  // Exactly the temporary name WriteFileAtomically gives a snapshot:
  // NAME.hbrbdb.tmp.<pid>.<counter>, NAME a valid database name.
  static const std::regex kPattern(R"(^[A-Za-z0-9_-][A-Za-z0-9_.-]*\.hbrbdb\.tmp\.[0-9]+\.[0-9]+$)");
  return std::regex_match(filename, kPattern);
}

void DatabaseRegistry::ValidateName(const std::string& name) {
  bool ok = !name.empty() && name.size() <= 128 && name[0] != '.';
  for (char c : name) {
    ok = ok && (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.');
  }
  if (!ok) {
    throw Error(ErrorCode::kInvalidArgument,
                "database name '" + proto::Abbreviate(name) +
                    "': use 1-128 characters of A-Z a-z 0-9 _ . - (not starting with '.')");
  }
  // Names whose files could be taken for another database's snapshot, log or
  // temporary file.
  for (const char* reserved : {".hbrbdb", ".wal", ".tmp."}) {
    if (name.find(reserved) != std::string::npos) {
      throw Error(ErrorCode::kInvalidArgument, "database name '" + proto::Abbreviate(name) +
                                                   "': may not contain '" + reserved + "'");
    }
  }
}

std::shared_ptr<Database> DatabaseRegistry::Create(const std::string& name,
                                                   std::uint32_t vocabulary_checksum,
                                                   ScoringType scoring) {
  ValidateName(name);
  // Held across the file writes: a create and a drop of one name never interleave.
  std::lock_guard lock(mutex_);
  if (databases_.count(name) != 0) {
    throw Error(ErrorCode::kAlreadyExists, "database '" + proto::Abbreviate(name) + "' already exists");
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
    throw Error(ErrorCode::kNotFound, "database '" + proto::Abbreviate(name) + "' does not exist");
  }
  if (it->second.durable) it->second.durable->MarkDropped();
  if (!data_dir_.empty()) DurableDatabase::Remove(data_dir_, name);
  databases_.erase(it);
}

std::shared_ptr<Database> DatabaseRegistry::Get(const std::string& name) const {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + proto::Abbreviate(name) + "' does not exist");
  }
  if (!it->second.database) {
    throw Error(ErrorCode::kDataLoss,
                "database '" + proto::Abbreviate(name) + "' is unavailable: it failed recovery: " + it->second.error);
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
  if (fs::create_directories(data_dir_, ec)) {
    fs::permissions(data_dir_, fs::perms::owner_all, ec);  // Created here: 0700.
  }
  if (ec) throw Error(ErrorCode::kIo, data_dir_ + ": cannot create directory: " + ec.message());
  if (lock_fd_ < 0) {
    const std::string lock_path = (fs::path(data_dir_) / "LOCK").string();
    const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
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
    if (IsInterruptedSnapshot(filename)) {
      // A snapshot a crash interrupted before its rename: never part of a database.
      std::error_code removed;
      fs::remove(file.path(), removed);
      spdlog::info("{}: removed a snapshot left half-written by a crash{}", file.path().string(),
                   removed ? ": " + removed.message() : std::string());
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
    } catch (const std::exception& e) {
      // Out of memory or any other failure while recovering one database makes
      // that database unavailable, never the server.
      outcome.error = data_dir_ + "/" + name + ": recovery failed: " + e.what();
      slot.error = outcome.error;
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
      errors.push_back("database '" + proto::Abbreviate(name) + "': " + e.what());
    }
  }
  return errors;
}

}  // namespace hbrb::server
