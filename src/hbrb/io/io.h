// Reading and writing vocabulary files of every supported format.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/util/files.h"  // ReadFileBytes, WriteFileAtomically, for the callers.

namespace hbrb {

enum class VocabularyFormat {
  kNative,         // hbrb's own format (read, write).
  kOrbSlamText,    // ORB-SLAM ORBvoc.txt (read, write).
  kOrbSlamBinary,  // ORB-SLAM2 PR #21 / HBRB reference .bin, 41-byte records (read, write).
  kYaml,           // DBoW2 / DBoW3 OpenCV YAML, optionally gzipped (read).
  kFbow,           // FBoW .fbow (read).
  kDbow3,          // DBoW3 binary .dbow3, uncompressed (read).
};

// "native", "orbslam-txt", "orbslam-bin", "yaml", "fbow", "dbow3".
const char* FormatName(VocabularyFormat format);
// Parses a writable format name (native, orbslam-txt, orbslam-bin); throws
// Error (kInvalidArgument) naming the accepted values otherwise.
VocabularyFormat ParseWritableFormat(const std::string& name);
// The writable format implied by a file name (case-insensitive): .hbrb native,
// .txt orbslam-txt, .bin orbslam-bin; throws Error (kInvalidArgument) listing
// them for any other name.
VocabularyFormat FormatFromExtension(const std::string& path);

// Recognises a format from the first bytes of a file (at least 16 where the
// file has them). Throws Error (kCorrupt) naming `source` when nothing matches.
VocabularyFormat DetectFormat(const std::uint8_t* head, std::size_t size,
                              const std::string& source);

struct LoadedVocabulary {
  VocabularyPtr vocabulary;                             // The tree.
  VocabularyFormat format = VocabularyFormat::kNative;  // Format it was read from.
};

// Reads a vocabulary file of any readable format, recognised by content.
LoadedVocabulary LoadVocabulary(const std::string& path);
// Parses an in-memory file of any readable format (used by LoadVocabulary and
// the fuzz targets); `source` names it in errors.
LoadedVocabulary ParseVocabulary(const std::uint8_t* data, std::size_t size,
                                 const std::string& source);
// Writes a vocabulary in a writable format; throws Error (kIo) on failure.
// The file appears complete or not at all (written to a temporary, renamed).
void SaveVocabulary(const Vocabulary& vocabulary, const std::string& path, VocabularyFormat format);
// The bytes SaveVocabulary would write.
std::vector<std::uint8_t> SerializeVocabulary(const Vocabulary& vocabulary,
                                              VocabularyFormat format);

// Per-format parsers of in-memory files. Each throws Error (kCorrupt, or
// kUnsupported) naming `source` and the line or byte offset at fault, checks
// every count against the file size before allocating, and leaves the tree
// checks (ids, cycles, word ids, depth) to Vocabulary::FromSpec.
//  - ORB-SLAM text and binary: node n is the n-th record, words numbered by
//    leaf order; blank lines are ignored (no phantom node); the binary reader
//    wants exactly nb_nodes - 1 records, no more, no less.
//  - YAML: the DBoW2/DBoW3 subset written by cv::FileStorage (block mappings,
//    sequences of "- { ... }" items), gzipped or not, descriptors with or
//    without DBoW3's "0 32 " prefix; explicit node and word ids.
//  - FBoW: nodes numbered in DBoW2 order (a block's children consecutive,
//    then depth first); word ids as stored; L is the deepest leaf; scoring L1
//    and weighting TF-IDF, which is what FBoW uses.
//  - DBoW3: explicit ids; compressed files throw kUnsupported.
TreeSpec ReadOrbSlamText(std::string_view text, const std::string& source);
TreeSpec ReadOrbSlamBinary(const std::uint8_t* data, std::size_t size, const std::string& source);
TreeSpec ReadYaml(const std::uint8_t* data, std::size_t size, const std::string& source);
TreeSpec ReadFbow(const std::uint8_t* data, std::size_t size, const std::string& source);
TreeSpec ReadDbow3(const std::uint8_t* data, std::size_t size, const std::string& source);

// Per-format writers. The ORB-SLAM formats number nodes by file position and
// words by leaf order; a tree whose ids cannot be written that way is
// renumbered (OrderForOrbSlam) and the result transforms identically up to
// that renumbering.
// Text output matches DBoW2's: "k L  scoring weighting", then one line per
// node "parent isLeaf b0 ... b31 weight" with the weight at 6 significant
// digits (so weights round to that precision; a file read back and written
// again is byte-identical).
std::string WriteOrbSlamText(const Vocabulary& vocabulary);
std::vector<std::uint8_t> WriteOrbSlamBinary(const Vocabulary& vocabulary);

// True when the ORB-SLAM formats can hold `spec` with its ids unchanged: node
// ids exactly 1..N-1 in order, every parent before its children, leaf word
// ids 0, 1, 2, ... in node order.
bool IsOrbSlamOrdered(const TreeSpec& spec);
// `spec` itself when IsOrbSlamOrdered, otherwise renumbered into DBoW2's
// order (the children of a node get consecutive ids, then each child is
// descended into depth first; words numbered by leaf order). Sibling order is
// kept, so quantisation is unchanged up to the renumbering.
TreeSpec OrderForOrbSlam(const TreeSpec& spec);

}  // namespace hbrb
