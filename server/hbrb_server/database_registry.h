// The server's named place databases.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "hbrb/database.h"

namespace hbrb::server {

class DatabaseRegistry {
 public:
  // Throws Error: kInvalidArgument for a bad name, kAlreadyExists.
  std::shared_ptr<Database> Create(const std::string& name, std::uint32_t vocabulary_checksum,
                                   ScoringType scoring);
  // Throws Error (kNotFound).
  void Drop(const std::string& name);
  std::shared_ptr<Database> Get(const std::string& name) const;
  // Name-sorted.
  std::vector<std::pair<std::string, std::shared_ptr<Database>>> List() const;

  // Writes one snapshot file per database (<dir>/<name>.hbrbdb) and removes
  // snapshots of dropped ones. Throws Error (kIo).
  void SaveSnapshots(const std::string& dir) const;
  // Loads every snapshot in dir; returns the number loaded. Throws Error.
  std::size_t LoadSnapshots(const std::string& dir);

  // Throws Error (kInvalidArgument) unless name is 1-128 of [A-Za-z0-9_.-]
  // and does not start with '.'.
  static void ValidateName(const std::string& name);

 private:
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<Database>> databases_;
};

}  // namespace hbrb::server
