// The request metadata of hbrb.v1 beyond the messages, shared by the client
// library and the server: what a proxy routes by, and the vocabulary a call
// expects with the refusal that names the served one.
#pragma once

#include <cstdint>
#include <cstdio>
#include <optional>
#include <string>
#include <string_view>

namespace hbrb::proto {

// The database a call concerns (every place- and keyframe-database call of
// the client library sends it): a proxy hashes it to pick the shard.
inline constexpr char kDatabaseKey[] = "x-hbrb-database";

// The vocabulary a call expects: its checksum as 8 hex digits (Info's).
inline constexpr char kExpectedVocabularyKey[] = "x-hbrb-vocabulary";

// 8 hex digits (either case) as a checksum; nullopt otherwise.
inline std::optional<std::uint32_t> ParseChecksumHex(std::string_view text) {
  if (text.size() != 8) return std::nullopt;
  std::uint32_t checksum = 0;
  for (char c : text) {
    std::uint32_t digit = 0;
    if (c >= '0' && c <= '9') {
      digit = static_cast<std::uint32_t>(c - '0');
    } else if (c >= 'a' && c <= 'f') {
      digit = static_cast<std::uint32_t>(c - 'a' + 10);
    } else if (c >= 'A' && c <= 'F') {
      digit = static_cast<std::uint32_t>(c - 'A' + 10);
    } else {
      return std::nullopt;
    }
    checksum = (checksum << 4) | digit;
  }
  return checksum;
}

inline std::string ChecksumHex(std::uint32_t checksum) {
  char hex[9];
  std::snprintf(hex, sizeof(hex), "%08x", checksum);
  return hex;
}

// The FAILED_PRECONDITION message of a call that expected another
// vocabulary; it starts with a fixed text the client reads the served
// checksum back from.
inline constexpr std::string_view kVocabularyMismatchPrefix = "this server serves vocabulary ";

inline std::string VocabularyMismatchMessage(std::uint32_t served, std::uint32_t expected) {
  return std::string(kVocabularyMismatchPrefix) + ChecksumHex(served) + ", the request expects " +
         ChecksumHex(expected) +
         " (a rollout in progress: the replicas serve different vocabularies)";
}

// The served checksum of a VocabularyMismatchMessage; nullopt for any other.
inline std::optional<std::uint32_t> ServedChecksumOfMismatch(std::string_view message) {
  if (message.substr(0, kVocabularyMismatchPrefix.size()) != kVocabularyMismatchPrefix) {
    return std::nullopt;
  }
  return ParseChecksumHex(message.substr(kVocabularyMismatchPrefix.size(), 8));
}

}  // namespace hbrb::proto
