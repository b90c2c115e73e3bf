#include "hbrb/train/descriptor_file.h"

#include <cstring>

#include "hbrb/io/io.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"

namespace hbrb {
namespace {

constexpr char kMagic[8] = {'H', 'B', 'R', 'B', 'D', 'E', 'S', 'C'};
constexpr std::size_t kHeaderBytes = 32;

}  // namespace

std::vector<std::uint8_t> SerializeDescriptorFile(const TrainingSet& set) {
  ByteWriter out(kHeaderBytes + set.descriptors.size() + set.num_images() * 16 + 4);
  out.Bytes(kMagic, 8);
  out.U32(kDescriptorFileVersion);
  out.U32(static_cast<std::uint32_t>(kDescriptorBytes));
  out.U64(set.num_images());
  out.U64(set.size());
  for (std::size_t i = 0; i < set.num_images(); ++i) {
    const std::size_t count = set.image_offsets[i + 1] - set.image_offsets[i];
    const std::string name = i < set.image_names.size() ? set.image_names[i] : std::string();
    out.U32(static_cast<std::uint32_t>(count));
    out.SizedString(name);
  }
  out.Bytes(set.descriptors.data(), set.descriptors.size());
  out.U32(Crc32c(out.bytes().data(), out.size()));
  return out.Take();
}

void WriteDescriptorFile(const std::string& path, const TrainingSet& set) {
  const std::vector<std::uint8_t> bytes = SerializeDescriptorFile(set);
  WriteFileAtomically(path, bytes.data(), bytes.size(), FileAccess::kUmask);
}

TrainingSet ParseDescriptorFile(const std::uint8_t* data, std::size_t size,
                                const std::string& source) {
  if (size < kHeaderBytes + 4)
    ThrowCorruptAt(source, size, "truncated: shorter than the 36-byte minimum");
  if (std::memcmp(data, kMagic, 8) != 0)
    ThrowCorruptAt(source, 0, "not a descriptor file (bad magic)");
  const std::uint32_t version = LoadLittleEndian<std::uint32_t>(data + 8);
  if (version != kDescriptorFileVersion) {
    ThrowCorruptAt(source, 8, "unsupported version " + std::to_string(version));
  }
  const std::uint32_t bytes_per = LoadLittleEndian<std::uint32_t>(data + 12);
  if (bytes_per != kDescriptorBytes) {
    ThrowCorruptAt(source, 12, "descriptor size " + std::to_string(bytes_per) + ", expected 32");
  }
  const std::uint32_t stored_crc = LoadLittleEndian<std::uint32_t>(data + size - 4);
  const std::uint32_t crc = Crc32c(data, size - 4);
  if (stored_crc != crc) ThrowCorruptAt(source, size - 4, "checksum mismatch");
  const std::uint64_t images = LoadLittleEndian<std::uint64_t>(data + 16);
  const std::uint64_t count = LoadLittleEndian<std::uint64_t>(data + 24);
  const std::size_t body_end = size - 4;
  if (images > body_end / 8)
    ThrowCorruptAt(source, 16, "image count " + std::to_string(images) + " too large");
  if (count > body_end / kDescriptorBytes) {
    ThrowCorruptAt(source, 24,
                   "descriptor count " + std::to_string(count) + " exceeds the file size");
  }
  TrainingSet set;
  set.image_offsets.reserve(images + 1);
  set.image_names.reserve(images);
  std::size_t offset = kHeaderBytes;
  std::uint64_t total = 0;
  for (std::uint64_t i = 0; i < images; ++i) {
    if (offset + 8 > body_end)
      ThrowCorruptAt(source, offset, "truncated image record " + std::to_string(i));
    const std::uint32_t n = LoadLittleEndian<std::uint32_t>(data + offset);
    const std::uint32_t name_length = LoadLittleEndian<std::uint32_t>(data + offset + 4);
    if (name_length > body_end - offset - 8) {
      ThrowCorruptAt(source, offset + 4,
                     "name length " + std::to_string(name_length) + " of image " +
                         std::to_string(i) + " runs past the end");
    }
    set.image_names.emplace_back(reinterpret_cast<const char*>(data + offset + 8), name_length);
    total += n;
    if (total > count) {
      ThrowCorruptAt(source, offset,
                     "image counts exceed the descriptor count " + std::to_string(count));
    }
    set.image_offsets.push_back(total);
    offset += 8 + name_length;
  }
  if (total != count) {
    ThrowCorruptAt(
        source, offset,
        "image counts sum to " + std::to_string(total) + ", header says " + std::to_string(count));
  }
  if (body_end - offset != count * kDescriptorBytes) {
    ThrowCorruptAt(source, offset,
                   "payload of " + std::to_string(body_end - offset) + " bytes, expected " +
                       std::to_string(count * kDescriptorBytes));
  }
  set.descriptors.assign(data + offset, data + body_end);
  return set;
}

TrainingSet ReadDescriptorFile(const std::string& path) {
  const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
  return ParseDescriptorFile(bytes.data(), bytes.size(), path);
}

void AppendTrainingSet(TrainingSet* set, const TrainingSet& more) {
  for (std::size_t i = 0; i < more.num_images(); ++i) {
    const std::size_t begin = more.image_offsets[i];
    const std::size_t n = more.image_offsets[i + 1] - begin;
    set->AddImage(more.descriptors.data() + begin * kDescriptorBytes, n,
                  i < more.image_names.size() ? more.image_names[i] : std::string());
  }
}

}  // namespace hbrb
