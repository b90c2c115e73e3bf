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
  kYaml,           // DBoW2 / DBoW3 OpenCV YAML, optionally gzipped (read, write).
  kFbow,           // FBoW .fbow (read, write).
  kDbow3,          // DBoW3 binary .dbow3, uncompressed (read, write).
};

// "native", "orbslam-txt", "orbslam-bin", "yaml", "fbow", "dbow3".
const char* FormatName(VocabularyFormat format);
// Parses a format name (every format is writable); throws Error
// (kInvalidArgument) naming the accepted values otherwise.
VocabularyFormat ParseWritableFormat(const std::string& name);
// The format implied by a file name (case-insensitive), after an optional
// ".gz": .hbrb native, .txt orbslam-txt, .bin orbslam-bin, .yml or .yaml
// yaml, .fbow fbow, .dbow3 dbow3; throws Error (kInvalidArgument) listing
// them for any other name.
VocabularyFormat FormatFromExtension(const std::string& path);
// True when `path` ends with ".gz" (case-insensitive): SaveVocabulary then
// writes the file gzip-compressed.
bool IsGzipPath(const std::string& path);
// The accepted names and extensions, for help and error messages:
// ".hbrb native, .txt orbslam-txt, ... (optionally .gz)".
const char* WritableFormatsHelp();

// Recognises a format from the first bytes of a file (at least 16 where the
// file has them). Throws Error (kCorrupt) naming `source` when nothing matches.
VocabularyFormat DetectFormat(const std::uint8_t* head, std::size_t size,
                              const std::string& source);

struct LoadedVocabulary {
  VocabularyPtr vocabulary;                             // The tree.
  VocabularyFormat format = VocabularyFormat::kNative;  // Format it was read from.
  bool gzipped = false;                                 // The file was gzip-compressed.
};

// Reads a vocabulary file of any readable format, recognised by content.
LoadedVocabulary LoadVocabulary(const std::string& path);
// Parses an in-memory file of any readable format (used by LoadVocabulary and
// the fuzz targets); `source` names it in errors.
LoadedVocabulary ParseVocabulary(const std::uint8_t* data, std::size_t size,
                                 const std::string& source);
// Writes a vocabulary in `format`, gzip-compressed when IsGzipPath(path);
// throws Error (kIo) on failure, Error (kInvalidArgument) for a tree the
// format cannot hold. The file appears complete or not at all (written to a
// temporary, renamed).
void SaveVocabulary(const Vocabulary& vocabulary, const std::string& path, VocabularyFormat format);
// The bytes SaveVocabulary would write (gzip-compressed when `gzip`).
std::vector<std::uint8_t> SerializeVocabulary(const Vocabulary& vocabulary, VocabularyFormat format,
                                              bool gzip = false);
// True when writing `vocabulary` in `format` renumbers its node and word ids
// (the ORB-SLAM formats and FBoW number by position; see OrderForOrbSlam).
bool WritingRenumbers(const Vocabulary& vocabulary, VocabularyFormat format);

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
//    then depth first); L is the deepest leaf; scoring L1 and weighting
//    TF-IDF, which is what FBoW uses. Word ids as stored when they are
//    exactly 0..W-1; otherwise (FBoW's trainer stores feature indices) the
//    leaves are renumbered in ascending order of their stored ids.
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
// Text output has DBoW2's layout: "k L  scoring weighting", then one line per
// node "parent isLeaf b0 ... b31 weight", the weight as the shortest decimal
// that reads back as the same double (so weights round-trip exactly, and a
// file DBoW2 wrote with 6 digits is written again byte for byte, weights
// below 10^5 at least).
std::string WriteOrbSlamText(const Vocabulary& vocabulary);
std::vector<std::uint8_t> WriteOrbSlamBinary(const Vocabulary& vocabulary);
// The DBoW2 / DBoW3 YAML writer produces what cv::FileStorage writes for
// DBoW2's save(): nodes in DBoW2's stack order, words by word id, descriptors
// without DBoW3's type prefix (both libraries read that), weights as OpenCV
// prints doubles (17 significant digits, "0." for integral values), flow
// mappings wrapped at OpenCV's margin.
std::string WriteYaml(const Vocabulary& vocabulary);
// DBoW3's toStream() layout, uncompressed, f64 weights.
std::vector<std::uint8_t> WriteDbow3(const Vocabulary& vocabulary);
// FBoW's layout (alignment 8, 32-byte descriptors, blocks breadth first,
// f32 weights). FBoW keeps no node ids, scoring, weighting or L: trees that
// are not L1 / TF-IDF with a leaf at depth L are refused (kInvalidArgument),
// and nodes are renumbered into DBoW2 order as the reader numbers them.
std::vector<std::uint8_t> WriteFbow(const Vocabulary& vocabulary);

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
