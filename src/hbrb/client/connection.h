// A connection to hbrb_server that pins the vocabulary it started with.
// C++11 (the public client package).
//
// Word ids belong to one vocabulary tree. A SLAM system that keeps bags of
// words across keyframes must never mix trees, so a Connection reads the
// served vocabulary's identity (its checksum, from Info) when it opens and
// checks every answer against it: an answer made with another vocabulary
// (after ActivateVocabulary swapped it on the server) throws
// VocabularyChangedError instead of returning foreign word ids. Repin()
// adopts the served vocabulary on purpose.
//
// Copies of a Connection share one channel and one pin. Thread-safe.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "hbrb/client/client_options.h"
#include "hbrb/client/dbow2_types.h"
#include "hbrb/util/error.h"

namespace hbrb {
namespace client {

// What identifies the vocabulary a connection is pinned to.
struct VocabularyIdentity {
  std::uint32_t checksum = 0;                      // CRC-32C of the tree.
  int branching = 0;                               // k.
  int depth = 0;                                   // L.
  std::uint64_t words = 0;                         // Number of words.
  dbow2::ScoringType scoring = dbow2::L1_NORM;     // Its scoring type.
  dbow2::WeightingType weighting = dbow2::TF_IDF;  // Its weighting type.
};

// An answer made with a vocabulary other than the pinned one.
class VocabularyChangedError : public Error {
 public:
  VocabularyChangedError(std::uint32_t pinned, std::uint32_t answered, const std::string& method);
  std::uint32_t pinned_checksum() const { return pinned_; }
  std::uint32_t answered_checksum() const { return answered_; }

 private:
  std::uint32_t pinned_;
  std::uint32_t answered_;
};

class Connection {
 public:
  // Connects, reads Info and pins the served vocabulary. Throws Error (a
  // failed call, or options that fail ClientOptions::Check).
  static Connection Open(const ClientOptions& options);

  // The pinned vocabulary.
  VocabularyIdentity pinned() const;
  // Reads Info again and pins the vocabulary served now.
  VocabularyIdentity Repin();
  // Throws VocabularyChangedError naming `method` unless `checksum` is the
  // pinned one.
  void CheckPinned(std::uint32_t checksum, const std::string& method) const;

  class Impl;
  // The library's side (for hbrb's own sources).
  Impl& impl() const { return *impl_; }

 private:
  explicit Connection(std::shared_ptr<Impl> impl);
  std::shared_ptr<Impl> impl_;
};

}  // namespace client
}  // namespace hbrb
