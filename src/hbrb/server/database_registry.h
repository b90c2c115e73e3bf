// The server's named place databases, durable under a data directory.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "hbrb/place/database.h"
#include "hbrb/place/durable_database.h"

namespace hbrb::server {

// What recovery found for one database.
struct DatabaseRecoveryOutcome {
  std::string name;           // Database name.
  bool recovered = false;     // False: unavailable, see `error`.
  DatabaseRecovery recovery;  // When recovered.
  std::string error;          // When not: the error, naming the file at fault.
};

// Thread-safe. With a data directory every database is a DurableDatabase
// (<dir>/<name>.hbrbdb + <dir>/<name>.wal) and every add or erase is on disk
// before it returns; without one, databases live in memory only.
class DatabaseRegistry {
 public:
  // `data_dir` empty: memory only.
  explicit DatabaseRegistry(std::string data_dir = "", DurabilityOptions durability = {});
  ~DatabaseRegistry();
  DatabaseRegistry(const DatabaseRegistry&) = delete;
  DatabaseRegistry& operator=(const DatabaseRegistry&) = delete;

  // Throws Error: kInvalidArgument for a bad name, kAlreadyExists (also for
  // the name of an unavailable database), kIo / kResourceExhausted when the
  // database's files cannot be written.
  std::shared_ptr<Database> Create(const std::string& name, std::uint32_t vocabulary_checksum,
                                   ScoringType scoring);
  // Removes a database and its files (an unavailable one too). Throws Error
  // (kNotFound, kIo).
  void Drop(const std::string& name);
  // Throws Error: kNotFound, or kDataLoss for a database that failed recovery
  // (the message names the file at fault).
  std::shared_ptr<Database> Get(const std::string& name) const;
  // Available databases, name-sorted.
  std::vector<std::pair<std::string, std::shared_ptr<Database>>> List() const;
  // Databases that failed recovery, name-sorted, with their errors.
  std::vector<std::pair<std::string, std::string>> Unavailable() const;

  // Takes the data directory (creating it if needed, and locking it: one
  // process at a time) and recovers every database in it; one outcome per
  // snapshot found. A database that fails is kept as unavailable: its files
  // are left untouched. Throws Error: kFailedPrecondition when another process
  // holds the directory, kIo when it cannot be created, locked or read.
  std::vector<DatabaseRecoveryOutcome> Recover();
  // Compacts every durable database (snapshot + empty log), so that the next
  // start replays nothing. Returns the errors, one line per database.
  std::vector<std::string> CompactAll();
  // Closes every database and unlocks the data directory (for another
  // process); the registry is empty afterwards.
  void Release();

  const std::string& data_dir() const { return data_dir_; }

  // Throws Error (kInvalidArgument) unless name is 1-128 of [A-Za-z0-9_.-],
  // does not start with '.' and holds none of ".hbrbdb", ".wal", ".tmp."
  // (names whose files could be taken for another database's).
  static void ValidateName(const std::string& name);
  // True for exactly the file names of snapshots whose writing a crash
  // interrupted (removed at start).
  static bool IsInterruptedSnapshot(const std::string& filename);

 private:
  struct Slot {
    std::shared_ptr<Database> database;        // Null when unavailable.
    std::shared_ptr<DurableDatabase> durable;  // Null in memory-only mode.
    std::string error;                         // Why it is unavailable.
  };

  const std::string data_dir_;
  int lock_fd_ = -1;  // Holds an exclusive flock on <data_dir>/LOCK.
  const DurabilityOptions durability_;
  mutable std::mutex mutex_;
  std::map<std::string, Slot> databases_;
};

}  // namespace hbrb::server
