// Helpers shared by the vocabulary file readers and writers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace hbrb::io_internal {

// Throws Error (kCorrupt) "<source>: <where>: <what>".
[[noreturn]] void ThrowCorrupt(const std::string& source, const std::string& where,
                               const std::string& what);
// Checks k (0..max_k), L (kMinDepth..kMaxDepth), scoring and weighting
// against hbrb/util/limits.h and stores them in `spec`; `where` names the
// place of the header in errors. The ORB-SLAM formats pass
// kOrbSlamMaxBranching, every other format kMaxBranching.
void SetHeader(long long k, long long L, long long scoring, long long weighting,
               const std::string& source, const std::string& where, int max_k, TreeSpec* spec);

// Throws Error (kInvalidArgument) unless ORB-SLAM's loader would accept the
// tree's k and L; `format` names the format being written.
void CheckOrbSlamShape(const Vocabulary& vocabulary, const char* format);

// True when `data` starts with the gzip magic.
bool IsGzip(const std::uint8_t* data, std::size_t size);
// Inflates a whole gzip stream (concatenated members included).
std::vector<std::uint8_t> Gunzip(const std::uint8_t* data, std::size_t size,
                                 const std::string& source);

// A whole gzip stream of `size` bytes (deterministic: no name, mtime 0).
std::vector<std::uint8_t> Gzip(const std::uint8_t* data, std::size_t size);

// True when the node ids of `spec` (a valid tree, ids 1..N) are the ones
// Dbow2NodeIds gives it, siblings in spec order.
bool IsInDbow2Order(const TreeSpec& spec);

// The children of every node of a valid tree (ids 1..N, the root 0): the
// children of node id p, in sibling order, are spec.nodes[index[i]] for i in
// [begin[p], begin[p + 1]).
struct TreeChildren {
  std::vector<std::uint32_t> begin;  // N + 2 entries.
  std::vector<std::uint32_t> index;  // N entries, positions in spec.nodes.
};
TreeChildren ChildrenOf(const TreeSpec& spec);

using hbrb::ByteReader;
using hbrb::ThrowCorruptAt;

}  // namespace hbrb::io_internal
