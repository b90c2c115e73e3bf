// The vocabulary ActivateVocabulary made active, kept in the data directory so
// that a restart serves it again.
#pragma once

#include <optional>
#include <string>

#include "hbrb/core/vocabulary.h"

namespace hbrb::server {

// Files: <data_dir>/vocabularies/<checksum>.hbrb (the native format) and
// <data_dir>/ACTIVE_VOCABULARY, one line naming that file relative to the
// data directory, each written atomically and durably (the vocabulary first,
// so the record never names a missing file). Returns the vocabulary file's
// path. Throws Error (kIo / kResourceExhausted) naming the file.
std::string PersistActiveVocabulary(const std::string& data_dir, const Vocabulary& vocabulary);

// The vocabulary file recorded as active, or nullopt when none is (nothing was
// activated, or no data directory). Throws Error (kCorrupt) naming the record
// when it names no file inside vocabularies/.
std::optional<std::string> ActiveVocabularyFile(const std::string& data_dir);

}  // namespace hbrb::server
