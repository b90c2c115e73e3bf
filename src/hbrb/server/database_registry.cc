#include "hbrb/server/database_registry.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <regex>

#include "hbrb/rpc/convert.h"
#include "hbrb/util/error.h"

namespace hbrb::server {
namespace {
constexpr const char* kSnapshotExtension = ".hbrbdb";
}  // namespace

void DatabaseRegistryOptions::Check() const {
  store.Check();
  logs.Check();
  compaction.Check();
  if (max_databases < 1 || max_databases > (1u << 20)) {
    throw Error(ErrorCode::kInvalidArgument,
                "max_databases " + std::to_string(max_databases) + " out of range 1..1048576");
  }
}

namespace {
DatabaseRegistryOptions Checked(DatabaseRegistryOptions options) {
  options.Check();
  return options;
}
}  // namespace

DatabaseRegistry::DatabaseRegistry(DatabaseRegistryOptions options)
    : options_(Checked(std::move(options))),
      resources_(std::make_shared<StoreResources>(options_.logs, options_.compaction)) {}

DatabaseRegistry::~DatabaseRegistry() { Release(); }

void DatabaseRegistry::Release() {
  std::lock_guard lock(mutex_);
  // Marked so that a call still holding one cannot write after the unlock.
  for (auto& [name, slot] : databases_) {
    if (slot.store) slot.store->Close();
  }
  databases_.clear();
  if (lock_fd_ >= 0) ::close(lock_fd_);
  lock_fd_ = -1;
}

bool DatabaseRegistry::IsInterruptedSnapshot(const std::string& filename) {
  // Exactly the temporary name WriteFileAtomically gives a snapshot:
  // NAME.hbrbdb.tmp.<pid>.<counter>, NAME a valid database name.
  static const std::regex kPattern(
      R"(^[A-Za-z0-9_-][A-Za-z0-9_.-]*\.hbrbdb\.tmp\.[0-9]+\.[0-9]+$)");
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

std::shared_ptr<PlaceStore> DatabaseRegistry::Create(const std::string& name,
                                                     std::uint32_t vocabulary_checksum,
                                                     ScoringType scoring) {
  ValidateName(name);
  // Held across the file writes: a create and a drop of one name never interleave.
  std::lock_guard lock(mutex_);
  if (databases_.count(name) != 0) {
    throw Error(ErrorCode::kAlreadyExists,
                "database '" + proto::Abbreviate(name) + "' already exists");
  }
  if (databases_.size() >= options_.max_databases) {
    throw Error(ErrorCode::kResourceExhausted, "the server holds " +
                                                   std::to_string(databases_.size()) +
                                                   " databases, the limit (--max-databases " +
                                                   std::to_string(options_.max_databases) + ")");
  }
  Slot slot;
  if (data_dir().empty()) {
    slot.store = std::make_shared<PlaceStore>(vocabulary_checksum, scoring, options_.store);
  } else {
    slot.store = PlaceStore::Create(data_dir(), name, vocabulary_checksum, scoring, options_.store,
                                    resources_);
  }
  auto store = slot.store;
  databases_.emplace(name, std::move(slot));
  return store;
}

std::shared_ptr<LoopDetector> DatabaseRegistry::Detector(const std::string& name,
                                                         const std::shared_ptr<PlaceStore>& store,
                                                         const VocabularyPtr& vocabulary,
                                                         const LoopDetectorOptions& options,
                                                         bool read_only) {
  std::unique_lock lock(mutex_);
  auto found = databases_.find(name);
  if (found == databases_.end() || found->second.store != store) {
    throw Error(ErrorCode::kNotFound,
                "database '" + proto::Abbreviate(name) + "' was dropped meanwhile");
  }
  Slot& slot = found->second;
  if (slot.detector && slot.detector->database() == store &&
      slot.detector_vocabulary == vocabulary && slot.detector->options() == options) {
    return slot.detector;
  }
  if (read_only) {
    // Never replaces the writer's sequence; a detector of its own, made
    // outside the registry's lock.
    lock.unlock();
    return std::make_shared<LoopDetector>(vocabulary, options, store);
  }
  // Constructed before the old one is replaced: invalid options leave it be.
  auto detector = std::make_shared<LoopDetector>(vocabulary, options, store);
  slot.detector = detector;
  slot.detector_vocabulary = vocabulary;
  return detector;
}

void DatabaseRegistry::Drop(const std::string& name) {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + proto::Abbreviate(name) + "' does not exist");
  }
  if (it->second.store) it->second.store->Close();
  if (!data_dir().empty()) PlaceStore::Remove(data_dir(), name);
  databases_.erase(it);
}

std::shared_ptr<PlaceStore> DatabaseRegistry::Get(const std::string& name) const {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "database '" + proto::Abbreviate(name) + "' does not exist");
  }
  if (!it->second.store) {
    throw Error(ErrorCode::kDataLoss,
                "database '" + proto::Abbreviate(name) +
                    "' is unavailable: it failed recovery: " + it->second.error);
  }
  return it->second.store;
}

std::shared_ptr<PlaceStore> DatabaseRegistry::Get(const std::string& name,
                                                  const VocabularyWords& served) {
  std::shared_ptr<PlaceStore> store = Get(name);
  const std::optional<StoredWord>& largest = store->largest_stored_word();
  if (store->vocabulary_checksum() != served.checksum || !largest || largest->id < served.words) {
    return store;
  }
  char vocabulary[16];
  std::snprintf(vocabulary, sizeof(vocabulary), "%08x", served.checksum);
  const std::string error = largest->where + ": word id " + std::to_string(largest->id) +
                            " beyond the " + std::to_string(served.words) +
                            " words of vocabulary " + vocabulary;
  {
    std::lock_guard lock(mutex_);
    auto it = databases_.find(name);
    if (it != databases_.end() && it->second.store == store) {
      store->Close();
      it->second = Slot{};
      it->second.error = error;
      spdlog::error("database '{}' is unavailable (its files are left as they are): {}",
                    proto::Abbreviate(name), error);
    }
  }
  throw Error(ErrorCode::kDataLoss, "database '" + proto::Abbreviate(name) +
                                        "' is unavailable: it failed recovery: " + error);
}

std::vector<std::pair<std::string, std::shared_ptr<PlaceStore>>> DatabaseRegistry::List() const {
  std::lock_guard lock(mutex_);
  std::vector<std::pair<std::string, std::shared_ptr<PlaceStore>>> available;
  for (const auto& [name, slot] : databases_) {
    if (slot.store) available.emplace_back(name, slot.store);
  }
  return available;
}

std::vector<std::pair<std::string, std::string>> DatabaseRegistry::Unavailable() const {
  std::lock_guard lock(mutex_);
  std::vector<std::pair<std::string, std::string>> unavailable;
  for (const auto& [name, slot] : databases_) {
    if (!slot.store) unavailable.emplace_back(name, slot.error);
  }
  return unavailable;
}

std::vector<DatabaseRecoveryOutcome> DatabaseRegistry::Recover(
    const std::optional<VocabularyWords>& served) {
  namespace fs = std::filesystem;
  std::vector<DatabaseRecoveryOutcome> outcomes;
  if (data_dir().empty()) return outcomes;
  std::error_code ec;
  if (fs::create_directories(data_dir(), ec)) {
    fs::permissions(data_dir(), fs::perms::owner_all, ec);  // Created here: 0700.
  }
  if (ec) throw Error(ErrorCode::kIo, data_dir() + ": cannot create directory: " + ec.message());
  if (lock_fd_ < 0) {
    const std::string lock_path = (fs::path(data_dir()) / "LOCK").string();
    const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (fd < 0) {
      throw Error(ErrorCode::kIo, lock_path + ": cannot open: " + std::strerror(errno));
    }
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int error_number = errno;
      ::close(fd);
      if (error_number == EWOULDBLOCK) {
        throw Error(ErrorCode::kFailedPrecondition,
                    data_dir() + ": in use by another server (" + lock_path + " is locked)");
      }
      throw Error(ErrorCode::kIo, lock_path + ": cannot lock: " + std::strerror(error_number));
    }
    lock_fd_ = fd;
  }
  std::vector<std::string> names;
  for (const auto& file : fs::directory_iterator(data_dir(), ec)) {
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
  if (ec) throw Error(ErrorCode::kIo, data_dir() + ": cannot list directory: " + ec.message());
  std::sort(names.begin(), names.end());
  for (const std::string& name : names) {
    DatabaseRecoveryOutcome outcome;
    outcome.name = name;
    Slot slot;
    try {
      ValidateName(name);
      slot.store =
          PlaceStore::Open(data_dir(), name, options_.store, resources_, &outcome.recovery, served);
      outcome.recovered = true;
    } catch (const Error& e) {
      outcome.error = e.what();
      slot.error = e.what();
    } catch (const std::exception& e) {
      // Out of memory or any other failure while recovering one database makes
      // that database unavailable, never the server.
      outcome.error = data_dir() + "/" + name + ": recovery failed: " + e.what();
      slot.error = outcome.error;
    }
    std::lock_guard lock(mutex_);
    databases_[name] = std::move(slot);
    outcomes.push_back(std::move(outcome));
  }
  return outcomes;
}

std::vector<std::string> DatabaseRegistry::CompactAll() {
  std::vector<std::pair<std::string, std::shared_ptr<PlaceStore>>> durable;
  if (data_dir().empty()) return {};
  {
    std::lock_guard lock(mutex_);
    for (const auto& [name, slot] : databases_) {
      if (slot.store) durable.emplace_back(name, slot.store);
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
