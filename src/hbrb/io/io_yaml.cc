// DBoW2 / DBoW3 vocabularies saved by OpenCV's FileStorage as YAML, plain
// or gzipped.
//
// The parser reads the subset of YAML these files use: block mappings of
// scalars, and block sequences of flow mappings ("- { key:value, ... }"),
// which is how DBoW2 and DBoW3 write every node and word.
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace {

using io_internal::ThrowCorrupt;

// One "key:value" of a flow mapping, or a block-mapping scalar.
struct Field {
  std::string_view key;
  std::string_view value;
  bool quoted = false;
};

class YamlCursor {
 public:
  YamlCursor(std::string_view text, const std::string& source) : text_(text), source_(source) {}

  bool AtEnd() const { return pos_ >= text_.size(); }
  std::size_t line() const { return line_; }
  // The line on which the last item read by FlowItem starts.
  std::size_t item_line() const { return item_line_; }
  char Peek() const { return AtEnd() ? '\0' : text_[pos_]; }

  [[noreturn]] void Fail(const std::string& what) const {
    ThrowCorrupt(source_, "line " + std::to_string(line_), what);
  }
  [[noreturn]] void FailAt(std::size_t line, const std::string& what) const {
    ThrowCorrupt(source_, "line " + std::to_string(line), what);
  }

  // Skips blank lines, comments, directives ("%YAML:1.0") and document
  // markers; returns the indentation of the next content line, or -1 at the end.
  int NextContentLine() {
    while (!AtEnd()) {
      std::size_t start = pos_;
      while (!AtEnd() && (Peek() == ' ' || Peek() == '\t')) ++pos_;
      const int indent = static_cast<int>(pos_ - start);
      char c = Peek();
      std::string_view rest = text_.substr(pos_);
      bool skip = c == '\n' || c == '\r' || c == '#' || (indent == 0 && c == '%') ||
                  (indent == 0 && (rest.starts_with("---") || rest.starts_with("...")));
      if (!skip) return AtEnd() ? -1 : indent;
      SkipToNextLine();
    }
    return -1;
  }

  void SkipToNextLine() {
    while (!AtEnd() && Peek() != '\n') ++pos_;
    if (!AtEnd()) {
      ++pos_;
      ++line_;
    }
  }

  // Reads "key:" at the cursor.
  std::string_view Key() {
    std::size_t start = pos_;
    while (!AtEnd() && IsKeyChar(Peek())) ++pos_;
    if (pos_ == start) Fail("expected a key" + Found());
    std::string_view key = text_.substr(start, pos_ - start);
    SkipSpaces();
    if (Peek() != ':') Fail("expected ':' after '" + std::string(key) + "'" + Found());
    ++pos_;
    return key;
  }

  // The rest of the line after a block-mapping key, trimmed; empty when the
  // value is a nested block on the following lines.
  std::string_view LineValue() {
    SkipSpaces();
    std::size_t start = pos_;
    while (!AtEnd() && Peek() != '\n' && Peek() != '#') ++pos_;
    std::size_t end = pos_;
    while (end > start && IsSpace(text_[end - 1])) --end;
    SkipToNextLine();
    return text_.substr(start, end - start);
  }

  // At a sequence item "- { ... }": reads its fields. False when the next
  // content line is not an item more indented than `parent_indent`.
  bool FlowItem(int parent_indent, std::vector<Field>* fields) {
    const std::size_t saved_pos = pos_;
    const std::size_t saved_line = line_;
    const int indent = NextContentLine();
    if (indent < 0 || indent <= parent_indent || Peek() != '-') {
      pos_ = saved_pos;
      line_ = saved_line;
      return false;
    }
    item_line_ = line_;
    ++pos_;
    SkipSpaces();
    if (Peek() != '{') Fail("expected a flow mapping '{ ... }' after '-'" + Found());
    ++pos_;
    fields->clear();
    while (true) {
      SkipBlanks();
      if (Peek() == '}') {
        ++pos_;
        break;
      }
      Field field;
      field.key = Key();
      SkipBlanks();
      if (Peek() == '"' || Peek() == '\'') {
        const char quote = Peek();
        ++pos_;
        std::size_t start = pos_;
        while (!AtEnd() && Peek() != quote) {
          if (Peek() == '\\') Fail("escape sequences are not supported in a quoted value");
          if (Peek() == '\n') ++line_;
          ++pos_;
        }
        if (AtEnd()) Fail("unterminated quoted value");
        field.value = text_.substr(start, pos_ - start);
        field.quoted = true;
        ++pos_;
      } else {
        std::size_t start = pos_;
        while (!AtEnd() && Peek() != ',' && Peek() != '}' && Peek() != '\n') ++pos_;
        std::size_t end = pos_;
        while (end > start && IsSpace(text_[end - 1])) --end;
        field.value = text_.substr(start, end - start);
      }
      fields->push_back(field);
      SkipBlanks();
      if (Peek() == ',') {
        ++pos_;
      } else if (Peek() != '}') {
        Fail("expected ',' or '}' in a flow mapping" + Found());
      }
    }
    SkipSpaces();
    if (!AtEnd() && Peek() != '\n' && Peek() != '#') Fail("unexpected text after '}'" + Found());
    SkipToNextLine();
    return true;
  }

  // Skips a nested block (lines more indented than `parent_indent`).
  void SkipBlock(int parent_indent) {
    while (true) {
      const std::size_t saved_pos = pos_;
      const std::size_t saved_line = line_;
      const int indent = NextContentLine();
      if (indent < 0 || indent <= parent_indent) {
        pos_ = saved_pos;
        line_ = saved_line;
        return;
      }
      SkipToNextLine();
    }
  }

 private:
  static bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r'; }
  static bool IsKeyChar(char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
  }
  void SkipSpaces() {
    while (!AtEnd() && IsSpace(Peek())) ++pos_;
  }
  // Spaces and line breaks inside a flow mapping.
  void SkipBlanks() {
    while (!AtEnd() && (IsSpace(Peek()) || Peek() == '\n')) {
      if (Peek() == '\n') ++line_;
      ++pos_;
    }
  }
  std::string Found() const {
    if (AtEnd()) return " (end of file)";
    if (Peek() == '\n') return " (end of line)";
    std::string token;
    for (std::size_t i = pos_; i < text_.size() && i < pos_ + 16 && text_[i] != '\n'; ++i) {
      unsigned char c = static_cast<unsigned char>(text_[i]);
      token += c >= 32 && c < 127 ? static_cast<char>(c) : '?';
    }
    return " (found '" + token + "')";
  }

  std::string_view text_;
  const std::string& source_;
  std::size_t pos_ = 0;
  std::size_t line_ = 1;
  std::size_t item_line_ = 0;
};

long long ParseInteger(std::string_view value, const YamlCursor& cursor, std::size_t line,
                       std::string_view what) {
  if (!value.empty() && value[0] == '+') value.remove_prefix(1);
  long long result = 0;
  auto [ptr, ec] = std::from_chars(value.data(), value.data() + value.size(), result);
  if (ec != std::errc() || ptr != value.data() + value.size()) {
    cursor.FailAt(line, std::string(what) + " is not an integer ('" +
                            std::string(value.substr(0, 24)) + "')");
  }
  return result;
}

double ParseReal(std::string_view value, const YamlCursor& cursor, std::size_t line,
                 std::string_view what) {
  if (!value.empty() && value[0] == '+') value.remove_prefix(1);
  double result = 0;
  auto [ptr, ec] = std::from_chars(value.data(), value.data() + value.size(), result);
  if (ec == std::errc::result_out_of_range) {
    // Subnormal or beyond double: strtod says which.
    result = std::strtod(std::string(value).c_str(), nullptr);
  } else if (ec != std::errc() || ptr != value.data() + value.size()) {
    cursor.FailAt(
        line, std::string(what) + " is not a number ('" + std::string(value.substr(0, 24)) + "')");
  }
  if (!std::isfinite(result)) cursor.FailAt(line, std::string(what) + " is not finite");
  return result;
}

// Parses "b0 b1 ... b31" (DBoW2) or "0 32 b0 ... b31" (DBoW3: OpenCV type,
// columns).
Descriptor ParseDescriptor(std::string_view text, const YamlCursor& cursor, std::size_t line,
                           const std::string& source) {
  long long values[kDescriptorBytes + 2];
  std::size_t count = 0;
  const char* p = text.data();
  const char* end = text.data() + text.size();
  while (true) {
    while (p != end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r')) ++p;
    if (p == end) break;
    if (count == kDescriptorBytes + 2) cursor.FailAt(line, "descriptor has more than 34 values");
    long long value = 0;
    auto [ptr, ec] = std::from_chars(p, end, value);
    if (ec != std::errc() ||
        (ptr != end && *ptr != ' ' && *ptr != '\t' && *ptr != '\n' && *ptr != '\r')) {
      cursor.FailAt(line, "descriptor value " + std::to_string(count + 1) + " is not an integer");
    }
    values[count++] = value;
    p = ptr;
  }
  std::size_t first = 0;
  if (count == kDescriptorBytes + 2) {
    // DBoW3 prefix: only CV_8UC1 (type 0) with 32 columns is an ORB descriptor.
    if (values[0] != 0 || values[1] != static_cast<long long>(kDescriptorBytes)) {
      throw Error(ErrorCode::kUnsupported,
                  source + ": line " + std::to_string(line) + ": descriptor of OpenCV type " +
                      std::to_string(values[0]) + " with " + std::to_string(values[1]) +
                      " columns; only 32-byte ORB descriptors (type 0) are supported");
    }
    first = 2;
  } else if (count != kDescriptorBytes) {
    cursor.FailAt(line, "descriptor has " + std::to_string(count) +
                            " values, expected 32 (or a type, a column count and 32)");
  }
  Descriptor descriptor{};
  for (std::size_t b = 0; b < kDescriptorBytes; ++b) {
    long long value = values[first + b];
    if (value < 0 || value > 255) {
      cursor.FailAt(line, "descriptor byte " + std::to_string(b) + " is " + std::to_string(value) +
                              ", expected 0..255");
    }
    descriptor[b] = static_cast<std::uint8_t>(value);
  }
  return descriptor;
}

const Field* FindField(const std::vector<Field>& fields, std::string_view key,
                       const YamlCursor& cursor, std::size_t line) {
  const Field* found = nullptr;
  for (const Field& field : fields) {
    if (field.key != key) continue;
    if (found != nullptr) cursor.FailAt(line, "field " + std::string(key) + " appears twice");
    found = &field;
  }
  if (found == nullptr) cursor.FailAt(line, "missing field " + std::string(key));
  return found;
}

struct WordEntry {
  long long word;
  long long node;
  std::size_t line;
};

TreeSpec ParseYamlText(std::string_view text, const std::string& source) {
  YamlCursor cursor(text, source);
  // Top level: find "vocabulary:", skipping any other key.
  int vocabulary_indent = -1;
  while (true) {
    int indent = cursor.NextContentLine();
    if (indent < 0) cursor.Fail("no 'vocabulary' mapping");
    std::string_view key = cursor.Key();
    std::string_view value = cursor.LineValue();
    if (key == "vocabulary" && value.empty()) {
      vocabulary_indent = indent;
      break;
    }
    cursor.SkipBlock(indent);
  }

  TreeSpec spec;
  long long header[4] = {0, 0, 0, 0};
  bool have_header[4] = {false, false, false, false};
  const char* header_keys[4] = {"k", "L", "scoringType", "weightingType"};
  bool have_nodes = false;
  bool have_words = false;
  std::vector<WordEntry> words;
  std::vector<Field> fields;
  while (true) {
    const int indent = cursor.NextContentLine();
    if (indent < 0 || indent <= vocabulary_indent) break;
    const std::size_t line = cursor.line();
    std::string_view key = cursor.Key();
    std::string_view value = cursor.LineValue();
    bool known = false;
    for (int h = 0; h < 4; ++h) {
      if (key != header_keys[h]) continue;
      if (have_header[h]) cursor.FailAt(line, std::string(key) + " appears twice");
      header[h] = ParseInteger(value, cursor, line, key);
      have_header[h] = true;
      // Checked here so that an error names this line.
      TreeSpec checked;
      long long probe[4] = {1, 1, 0, 0};
      probe[h] = header[h];
      io_internal::SetHeader(probe[0], probe[1], probe[2], probe[3], source,
                             "line " + std::to_string(line), kMaxBranching, &checked);
      known = true;
    }
    if (key == "nodes" || key == "words") {
      if (!value.empty() && value != "[]") {
        cursor.FailAt(line, std::string(key) + " must be a sequence of '- { ... }' items");
      }
      bool& seen = key == "nodes" ? have_nodes : have_words;
      if (seen) cursor.FailAt(line, std::string(key) + " appears twice");
      seen = true;
      known = true;
      const bool is_nodes = key == "nodes";
      while (true) {
        if (!cursor.FlowItem(indent, &fields)) break;
        const std::size_t at = cursor.item_line();
        if (is_nodes) {
          if (spec.nodes.size() + 1 >= std::numeric_limits<NodeId>::max()) {
            cursor.FailAt(at, "too many nodes");
          }
          NodeRecord node;
          long long id =
              ParseInteger(FindField(fields, "nodeId", cursor, at)->value, cursor, at, "nodeId");
          long long parent = ParseInteger(FindField(fields, "parentId", cursor, at)->value, cursor,
                                          at, "parentId");
          if (id < 1 || id > std::numeric_limits<NodeId>::max()) {
            cursor.FailAt(at, "nodeId " + std::to_string(id) + " out of range");
          }
          if (parent < 0 || parent > std::numeric_limits<NodeId>::max()) {
            cursor.FailAt(at, "parentId " + std::to_string(parent) + " out of range");
          }
          node.id = static_cast<NodeId>(id);
          node.parent = static_cast<NodeId>(parent);
          node.weight =
              ParseReal(FindField(fields, "weight", cursor, at)->value, cursor, at, "weight");
          node.descriptor = ParseDescriptor(FindField(fields, "descriptor", cursor, at)->value,
                                            cursor, at, source);
          spec.nodes.push_back(node);
        } else {
          WordEntry entry;
          entry.word =
              ParseInteger(FindField(fields, "wordId", cursor, at)->value, cursor, at, "wordId");
          entry.node =
              ParseInteger(FindField(fields, "nodeId", cursor, at)->value, cursor, at, "nodeId");
          entry.line = at;
          words.push_back(entry);
        }
      }
    }
    if (!known) cursor.SkipBlock(indent);
  }
  for (int h = 0; h < 4; ++h) {
    if (!have_header[h]) cursor.Fail(std::string("vocabulary has no ") + header_keys[h]);
  }
  if (!have_nodes) cursor.Fail("vocabulary has no nodes");
  if (!have_words) cursor.Fail("vocabulary has no words");
  io_internal::SetHeader(header[0], header[1], header[2], header[3], source, "vocabulary",
                         kMaxBranching, &spec);

  // Node ids must be 1..N (N nodes but the root); position_of[id] = index + 1.
  const std::size_t count = spec.nodes.size();
  std::vector<std::uint32_t> position_of(count + 1, 0);
  for (std::size_t i = 0; i < count; ++i) {
    const NodeRecord& node = spec.nodes[i];
    if (node.id > count) {
      ThrowCorrupt(source, "nodes[" + std::to_string(i) + "]",
                   "nodeId " + std::to_string(node.id) + " outside 1.." + std::to_string(count));
    }
    if (node.parent > count) {
      ThrowCorrupt(
          source, "nodes[" + std::to_string(i) + "]",
          "parentId " + std::to_string(node.parent) + " outside 0.." + std::to_string(count));
    }
    if (position_of[node.id] != 0) {
      ThrowCorrupt(source, "nodes[" + std::to_string(i) + "]",
                   "nodeId " + std::to_string(node.id) + " appears twice");
    }
    position_of[node.id] = static_cast<std::uint32_t>(i + 1);
  }
  for (const WordEntry& entry : words) {
    if (entry.word < 0 || static_cast<std::size_t>(entry.word) >= words.size()) {
      cursor.FailAt(entry.line, "wordId " + std::to_string(entry.word) + " outside 0.." +
                                    std::to_string(words.size() - 1));
    }
    if (entry.node < 1 || static_cast<std::size_t>(entry.node) > count ||
        position_of[static_cast<std::size_t>(entry.node)] == 0) {
      cursor.FailAt(entry.line, "nodeId " + std::to_string(entry.node) + " is not a node");
    }
    NodeRecord& node = spec.nodes[position_of[static_cast<std::size_t>(entry.node)] - 1];
    if (node.is_leaf) {
      cursor.FailAt(entry.line, "node " + std::to_string(entry.node) + " has two words");
    }
    node.is_leaf = true;
    node.word = static_cast<WordId>(entry.word);
  }
  return spec;
}

}  // namespace

TreeSpec ReadYaml(const std::uint8_t* data, std::size_t size, const std::string& source) {
  if (io_internal::IsGzip(data, size)) {
    std::vector<std::uint8_t> text = io_internal::Gunzip(data, size, source);
    return ParseYamlText(std::string_view(reinterpret_cast<const char*>(text.data()), text.size()),
                         source);
  }
  return ParseYamlText(std::string_view(reinterpret_cast<const char*>(data), size), source);
}

}  // namespace hbrb

// ---------------------------------------------------------------------------
// Writer.

namespace hbrb {
namespace {

// OpenCV's FileStorage breaks a flow mapping before a "key:value" whose end
// would pass this column, and indents the continuation to the mapping's level.
constexpr std::size_t kYamlWrapMargin = 71;
constexpr std::size_t kYamlFlowIndent = 10;

// A double as cv::FileStorage prints it: "<integer>." when integral,
// otherwise %.16e.
void AppendOpenCvDouble(double value, std::string* out) {
  char buffer[40];
  if (std::abs(value) < 2147483647.0 && value == std::nearbyint(value)) {
    auto end = std::to_chars(buffer, buffer + sizeof(buffer), static_cast<long long>(value));
    out->append(buffer, end.ptr);
    *out += '.';
    return;
  }
  auto end =
      std::to_chars(buffer, buffer + sizeof(buffer), value, std::chars_format::scientific, 16);
  out->append(buffer, end.ptr);
}

// Builds the "- { key:value, ... }" lines of one sequence item.
class FlowItem {
 public:
  explicit FlowItem(std::string* out) : out_(out), line_start_(out->size()) {
    out_->append("      - {");
  }
  void Field(std::string_view key, std::string_view value) {
    if (!first_) *out_ += ',';
    first_ = false;
    const std::size_t end_column = out_->size() - line_start_ + key.size() + value.size();
    if (end_column > kYamlWrapMargin && end_column - kYamlFlowIndent > 10) {
      *out_ += '\n';
      line_start_ = out_->size();
      out_->append(kYamlFlowIndent, ' ');
    } else {
      *out_ += ' ';
    }
    out_->append(key);
    *out_ += ':';
    out_->append(value);
  }
  void Unsigned(std::string_view key, std::uint64_t value) {
    char buffer[24];
    auto end = std::to_chars(buffer, buffer + sizeof(buffer), value);
    Field(key, std::string_view(buffer, static_cast<std::size_t>(end.ptr - buffer)));
  }
  void End() { out_->append(" }\n"); }

 private:
  std::string* out_;
  std::size_t line_start_;
  bool first_ = true;
};

}  // namespace

std::string WriteYaml(const Vocabulary& vocabulary) {
  const TreeSpec spec = vocabulary.ToSpec();
  const io_internal::TreeChildren tree = io_internal::ChildrenOf(spec);
  std::string out;
  out.reserve(256 + spec.nodes.size() * 190);
  out += "%YAML:1.0\n---\nvocabulary:\n";
  auto header_line = [&](std::string_view key, int value) {
    out.append("   ").append(key).append(": ").append(std::to_string(value)).append("\n");
  };
  header_line("k", spec.k);
  header_line("L", spec.L);
  header_line("scoringType", static_cast<int>(spec.scoring));
  header_line("weightingType", static_cast<int>(spec.weighting));
  out.append("   nodes:\n");
  // DBoW2's order: a stack of parents, each writing all its children, the
  // internal ones pushed in order (so the last one is descended into first).
  std::vector<NodeId> parents = {0};
  std::vector<NodeId> node_of_word(vocabulary.num_words(), 0);
  std::string value;
  while (!parents.empty()) {
    const NodeId parent = parents.back();
    parents.pop_back();
    for (std::uint32_t c = tree.begin[parent]; c < tree.begin[parent + 1]; ++c) {
      const NodeRecord& node = spec.nodes[tree.index[c]];
      FlowItem item(&out);
      item.Unsigned("nodeId", node.id);
      item.Unsigned("parentId", parent);
      value.clear();
      AppendOpenCvDouble(node.is_leaf ? node.weight : 0.0, &value);
      item.Field("weight", value);
      value.assign(1, '"');
      for (std::uint8_t byte : node.descriptor) {
        char digits[4];
        auto end = std::to_chars(digits, digits + sizeof(digits), unsigned{byte});
        value.append(digits, end.ptr).push_back(' ');
      }
      value.push_back('"');
      item.Field("descriptor", value);
      item.End();
      if (node.is_leaf) {
        node_of_word[node.word] = node.id;
      } else {
        parents.push_back(node.id);
      }
    }
  }
  out += "   words:\n";
  for (std::size_t word = 0; word < node_of_word.size(); ++word) {
    FlowItem item(&out);
    item.Unsigned("wordId", word);
    item.Unsigned("nodeId", node_of_word[word]);
    item.End();
  }
  return out;
}

}  // namespace hbrb
