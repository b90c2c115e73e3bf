// Descriptor files: packed ORB descriptors grouped by image, for caching
// extracted features and feeding the trainer.
//
// Layout (all integers little-endian):
//   offset 0   8 bytes  magic "HBRBDESC"
//   offset 8   u32      version (1)
//   offset 12  u32      bytes per descriptor (32)
//   offset 16  u64      number of images I
//   offset 24  u64      number of descriptors N
//   offset 32  I image records: u32 descriptor count, u32 name length, name bytes (UTF-8)
//   then       N x 32 bytes of descriptors, image after image, in record order
//   last 4     u32      CRC-32C (Castagnoli) of every byte before it
// The counts of the image records sum to N. A reader rejects a file whose
// magic, version, sizes, counts or checksum do not match, naming the file and
// the offset at fault.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/train/train.h"

namespace hbrb {

inline constexpr std::uint32_t kDescriptorFileVersion = 1;

// The bytes of a descriptor file holding `set`.
std::vector<std::uint8_t> SerializeDescriptorFile(const TrainingSet& set);
// Writes `set` to `path` atomically; throws Error (kIo) on failure.
void WriteDescriptorFile(const std::string& path, const TrainingSet& set);
// Parses an in-memory descriptor file; throws Error (kCorrupt) naming `source`.
TrainingSet ParseDescriptorFile(const std::uint8_t* data, std::size_t size,
                                const std::string& source);
// Reads a descriptor file; throws Error (kNotFound, kIo, kCorrupt) naming it.
TrainingSet ReadDescriptorFile(const std::string& path);
// Appends every image of `more` to `set`.
void AppendTrainingSet(TrainingSet* set, const TrainingSet& more);

}  // namespace hbrb
