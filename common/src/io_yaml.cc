// DBoW2 / DBoW3 vocabularies saved by OpenCV's FileStorage as YAML, plain
// or gzipped.
#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <system_error>
#include <vector>

#include <opencv2/core.hpp>

#include "hbrb/io.h"
#include "io_internal.h"

namespace hbrb {
namespace {

using io_internal::ThrowCorrupt;

// Reads an integer field of a mapping; `where` names the mapping in errors.
long long IntField(const cv::FileNode& map, const char* key, const std::string& source,
                   const std::string& where) {
  cv::FileNode node = map[key];
  if (node.empty() || node.isNone()) ThrowCorrupt(source, where, std::string("missing ") + key);
  if (!node.isInt()) ThrowCorrupt(source, where, std::string(key) + " is not an integer");
  return static_cast<int>(node);
}

double RealField(const cv::FileNode& map, const char* key, const std::string& source,
                 const std::string& where) {
  cv::FileNode node = map[key];
  if (node.empty() || node.isNone()) ThrowCorrupt(source, where, std::string("missing ") + key);
  if (!node.isInt() && !node.isReal()) {
    ThrowCorrupt(source, where, std::string(key) + " is not a number");
  }
  double value = node.isInt() ? static_cast<double>(static_cast<int>(node))
                              : static_cast<double>(node);
  if (!std::isfinite(value)) ThrowCorrupt(source, where, std::string(key) + " is not finite");
  return value;
}

// Parses "b0 b1 ... b31" (DBoW2) or "0 32 b0 ... b31" (DBoW3: type, columns).
Descriptor ParseDescriptor(const std::string& text, const std::string& source,
                           const std::string& where) {
  std::vector<long long> values;
  values.reserve(kDescriptorBytes + 2);
  const char* p = text.data();
  const char* end = text.data() + text.size();
  while (true) {
    while (p != end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r')) ++p;
    if (p == end) break;
    if (values.size() > kDescriptorBytes + 2) {
      ThrowCorrupt(source, where, "descriptor has more than 34 values");
    }
    long long value = 0;
    auto [ptr, ec] = std::from_chars(p, end, value);
    if (ec != std::errc() || (ptr != end && *ptr != ' ' && *ptr != '\t' && *ptr != '\n' &&
                              *ptr != '\r')) {
      ThrowCorrupt(source, where, "descriptor value " + std::to_string(values.size() + 1) +
                                      " is not an integer");
    }
    values.push_back(value);
    p = ptr;
  }
  std::size_t first = 0;
  if (values.size() == kDescriptorBytes + 2) {
    // DBoW3 prefix: OpenCV type then columns; only CV_8UC1 x 32 is an ORB descriptor.
    if (values[0] != 0 || values[1] != static_cast<long long>(kDescriptorBytes)) {
      throw Error(ErrorCode::kUnsupported,
                  source + ": " + where + ": descriptor of OpenCV type " +
                      std::to_string(values[0]) + " with " + std::to_string(values[1]) +
                      " columns; only 32-byte ORB descriptors (type 0) are supported");
    }
    first = 2;
  } else if (values.size() != kDescriptorBytes) {
    ThrowCorrupt(source, where,
                 "descriptor has " + std::to_string(values.size()) +
                     " values, expected 32 (or a type and column count and 32)");
  }
  Descriptor descriptor{};
  for (std::size_t b = 0; b < kDescriptorBytes; ++b) {
    long long value = values[first + b];
    if (value < 0 || value > 255) {
      ThrowCorrupt(source, where, "descriptor byte " + std::to_string(b) + " is " +
                                      std::to_string(value) + ", expected 0..255");
    }
    descriptor[b] = static_cast<std::uint8_t>(value);
  }
  return descriptor;
}

TreeSpec ReadYamlText(const std::string& text, const std::string& source) {
  cv::FileStorage storage;
  storage.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY |
                         cv::FileStorage::FORMAT_YAML);
  if (!storage.isOpened()) ThrowCorrupt(source, "YAML", "not valid OpenCV YAML");
  cv::FileNode vocabulary = storage["vocabulary"];
  if (vocabulary.empty() || !vocabulary.isMap()) {
    ThrowCorrupt(source, "YAML", "no 'vocabulary' mapping");
  }
  const std::string header = "vocabulary";
  TreeSpec spec;
  io_internal::SetHeader(IntField(vocabulary, "k", source, header),
                         IntField(vocabulary, "L", source, header),
                         IntField(vocabulary, "scoringType", source, header),
                         IntField(vocabulary, "weightingType", source, header), source, header,
                         &spec);
  cv::FileNode nodes = vocabulary["nodes"];
  if (nodes.empty() || !nodes.isSeq()) ThrowCorrupt(source, header, "no 'nodes' sequence");
  const std::size_t count = nodes.size();
  if (count >= std::numeric_limits<NodeId>::max()) ThrowCorrupt(source, header, "too many nodes");
  spec.nodes.resize(count);
  // index_of[id] = position + 1 in spec.nodes, for the word list.
  std::vector<std::uint32_t> index_of(count + 1, 0);
  cv::FileNodeIterator node_it = nodes.begin();
  for (std::size_t i = 0; i < count; ++i, ++node_it) {
    const std::string where = "nodes[" + std::to_string(i) + "]";
    cv::FileNode item = *node_it;
    if (!item.isMap()) ThrowCorrupt(source, where, "not a mapping");
    NodeRecord& node = spec.nodes[i];
    long long id = IntField(item, "nodeId", source, where);
    long long parent = IntField(item, "parentId", source, where);
    if (id < 1 || static_cast<std::size_t>(id) > count) {
      ThrowCorrupt(source, where, "nodeId " + std::to_string(id) + " outside 1.." +
                                      std::to_string(count));
    }
    if (parent < 0 || static_cast<std::size_t>(parent) > count) {
      ThrowCorrupt(source, where, "parentId " + std::to_string(parent) + " outside 0.." +
                                      std::to_string(count));
    }
    if (index_of[static_cast<std::size_t>(id)] != 0) {
      ThrowCorrupt(source, where, "nodeId " + std::to_string(id) + " appears twice");
    }
    index_of[static_cast<std::size_t>(id)] = static_cast<std::uint32_t>(i + 1);
    node.id = static_cast<NodeId>(id);
    node.parent = static_cast<NodeId>(parent);
    node.weight = RealField(item, "weight", source, where);
    cv::FileNode descriptor = item["descriptor"];
    if (descriptor.empty() || !descriptor.isString()) {
      ThrowCorrupt(source, where, "missing descriptor string");
    }
    node.descriptor = ParseDescriptor(static_cast<std::string>(descriptor), source, where);
  }
  cv::FileNode words = vocabulary["words"];
  if (words.empty() || !words.isSeq()) ThrowCorrupt(source, header, "no 'words' sequence");
  const std::size_t word_count = words.size();
  cv::FileNodeIterator word_it = words.begin();
  for (std::size_t i = 0; i < word_count; ++i, ++word_it) {
    const std::string where = "words[" + std::to_string(i) + "]";
    cv::FileNode item = *word_it;
    if (!item.isMap()) ThrowCorrupt(source, where, "not a mapping");
    long long word = IntField(item, "wordId", source, where);
    long long id = IntField(item, "nodeId", source, where);
    if (word < 0 || static_cast<std::size_t>(word) >= word_count) {
      ThrowCorrupt(source, where, "wordId " + std::to_string(word) + " outside 0.." +
                                      std::to_string(word_count - 1));
    }
    if (id < 1 || static_cast<std::size_t>(id) > count ||
        index_of[static_cast<std::size_t>(id)] == 0) {
      ThrowCorrupt(source, where, "nodeId " + std::to_string(id) + " is not a node");
    }
    NodeRecord& node = spec.nodes[index_of[static_cast<std::size_t>(id)] - 1];
    if (node.is_leaf) {
      ThrowCorrupt(source, where, "node " + std::to_string(id) + " has two words");
    }
    node.is_leaf = true;
    node.word = static_cast<WordId>(word);
  }
  return spec;
}

}  // namespace

TreeSpec ReadYaml(const std::uint8_t* data, std::size_t size, const std::string& source) {
  std::string text;
  if (io_internal::IsGzip(data, size)) {
    std::vector<std::uint8_t> inflated = io_internal::Gunzip(data, size, source);
    text.assign(inflated.begin(), inflated.end());
  } else {
    text.assign(reinterpret_cast<const char*>(data), size);
  }
  if (text.find('\0') != std::string::npos) {
    ThrowCorrupt(source, "offset " + std::to_string(text.find('\0')), "NUL byte in YAML text");
  }
  try {
    return ReadYamlText(text, source);
  } catch (const cv::Exception& e) {
    ThrowCorrupt(source, "YAML", "not valid OpenCV YAML: " + e.msg);
  }
}

}  // namespace hbrb
