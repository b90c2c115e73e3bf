// ORB-SLAM text vocabulary (ORBvoc.txt): reader and writer.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>
#include <string_view>
#include <system_error>

#include "hbrb/io/io.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace {

using io_internal::ThrowCorrupt;

// Walks the text one token at a time, counting lines.
class TextCursor {
 public:
  TextCursor(std::string_view text, const std::string& source)
      : p_(text.data()), end_(text.data() + text.size()), source_(source) {}

  std::size_t line() const { return line_; }
  bool AtEnd() const { return p_ == end_; }

  // Skips blank lines; false at the end of the text. Leaves the cursor at the
  // first character of a non-blank line, with line() its number.
  bool NextNonBlankLine() {
    while (p_ != end_) {
      const char* q = p_;
      while (q != end_ && IsSpace(*q)) ++q;
      if (q == end_) {
        p_ = q;
        return false;
      }
      if (*q != '\n') {
        p_ = q;
        return true;
      }
      p_ = q + 1;
      ++line_;
    }
    return false;
  }

  // Parses an unsigned decimal no larger than `max`.
  std::uint64_t Unsigned(std::uint64_t max, const char* what) {
    SkipSpaces();
    const char* start = p_;
    std::uint64_t value = 0;
    while (p_ != end_ && static_cast<unsigned>(*p_ - '0') < 10) {
      value = value * 10 + static_cast<unsigned>(*p_ - '0');
      if (value > max) Fail(std::string(what) + " out of range (max " + std::to_string(max) + ")");
      ++p_;
    }
    if (p_ == start) Fail(std::string("expected ") + what + Found());
    EndOfToken(what);
    return value;
  }

  // Parses the 32 descriptor bytes (decimals 0..255). The hot loop of the
  // reader: works on a local pointer, which stores to `out` cannot alias.
  void DescriptorBytes(Descriptor* out) {
    const char* p = p_;
    const char* const end = end_;
    for (std::size_t b = 0; b < kDescriptorBytes; ++b) {
      while (p != end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
      unsigned value = 0;
      int digits = 0;
      while (p != end && static_cast<unsigned>(*p - '0') < 10 && digits < 4) {
        value = value * 10 + static_cast<unsigned>(*p - '0');
        ++p;
        ++digits;
      }
      if (digits == 0 || value > 255 ||
          (p != end && *p != ' ' && *p != '\t' && *p != '\r' && *p != '\n')) {
        p_ = p;
        Fail(digits == 0 ? "expected descriptor byte " + std::to_string(b) + Found()
                         : "descriptor byte " + std::to_string(b) + " is not a decimal 0..255");
      }
      (*out)[b] = static_cast<std::uint8_t>(value);
    }
    p_ = p;
  }

  // Parses a signed decimal for the header (range-checked by the caller).
  long long Signed(const char* what) {
    SkipSpaces();
    long long value = 0;
    auto [ptr, ec] = std::from_chars(p_, end_, value);
    if (ec == std::errc::result_out_of_range) Fail(std::string(what) + " out of range");
    if (ec != std::errc()) Fail(std::string("expected ") + what + Found());
    p_ = ptr;
    EndOfToken(what);
    return value;
  }

  double Real(const char* what) {
    SkipSpaces();
    double value = 0;
    auto [ptr, ec] = std::from_chars(p_, end_, value);
    if (ec == std::errc::result_out_of_range) {
      // Subnormal values (which DBoW2 can print) are kept as strtod reads them;
      // overflow gives infinity and fails below.
      std::string token(p_, ptr);
      value = std::strtod(token.c_str(), nullptr);
    } else if (ec != std::errc()) {
      Fail(std::string("expected ") + what + Found());
    }
    p_ = ptr;
    EndOfToken(what);
    if (!std::isfinite(value)) Fail(std::string(what) + " is not a finite number");
    return value;
  }

  // Requires the end of the current line and moves past it.
  void EndOfLine() {
    SkipSpaces();
    if (p_ == end_) return;
    if (*p_ != '\n') Fail("unexpected text after the last field" + Found());
    ++p_;
    ++line_;
  }

  [[noreturn]] void Fail(const std::string& what) const {
    ThrowCorrupt(source_, "line " + std::to_string(line_), what);
  }

 private:
  static bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r'; }
  void SkipSpaces() {
    while (p_ != end_ && IsSpace(*p_)) ++p_;
  }
  void EndOfToken(const char* what) const {
    if (p_ != end_ && !IsSpace(*p_) && *p_ != '\n') Fail(std::string("bad ") + what + Found());
  }
  std::string Found() const {
    if (p_ == end_) return " (end of file)";
    if (*p_ == '\n') return " (end of line)";
    const char* q = p_;
    while (q != end_ && q - p_ < 16 && !IsSpace(*q) && *q != '\n') ++q;
    if (q == p_) q = p_ + 1;
    std::string token;
    for (const char* c = p_; c != q; ++c) {
      token +=
          (static_cast<unsigned char>(*c) >= 32 && static_cast<unsigned char>(*c) < 127) ? *c : '?';
    }
    return " (found '" + token + "')";
  }

  const char* p_;
  const char* end_;
  const std::string& source_;
  std::size_t line_ = 1;
};

void AppendUnsigned(std::uint64_t value, std::string* out) {
  char buffer[24];
  auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  out->append(buffer, result.ptr);
}

}  // namespace

TreeSpec ReadOrbSlamText(std::string_view text, const std::string& source) {
  TreeSpec spec;
  TextCursor cursor(text, source);
  if (!cursor.NextNonBlankLine()) ThrowCorrupt(source, "line 1", "empty file (no header)");
  long long k = cursor.Signed("k");
  long long L = cursor.Signed("L");
  long long scoring = cursor.Signed("scoring type");
  long long weighting = cursor.Signed("weighting type");
  std::size_t header_line = cursor.line();
  cursor.EndOfLine();
  io_internal::SetHeader(k, L, scoring, weighting, source, "line " + std::to_string(header_line),
                         kOrbSlamMaxBranching, &spec);

  // Every node line holds at least 36 characters, which bounds the count.
  spec.nodes.reserve(std::min<std::size_t>(
      static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1,
      text.size() / 36 + 1));
  WordId next_word = 0;
  while (cursor.NextNonBlankLine()) {
    if (spec.nodes.size() >= std::numeric_limits<NodeId>::max() - 1) {
      cursor.Fail("too many nodes");
    }
    NodeRecord node;
    node.id = static_cast<NodeId>(spec.nodes.size() + 1);
    node.parent =
        static_cast<NodeId>(cursor.Unsigned(std::numeric_limits<NodeId>::max(), "parent id"));
    if (node.parent >= node.id) {
      cursor.Fail("parent id " + std::to_string(node.parent) + " of node " +
                  std::to_string(node.id) + " does not name an earlier node");
    }
    if (node.parent > 0 && spec.nodes[node.parent - 1].is_leaf) {
      cursor.Fail("parent " + std::to_string(node.parent) + " of node " + std::to_string(node.id) +
                  " is a leaf");
    }
    node.is_leaf = cursor.Unsigned(1, "leaf flag (0 or 1)") == 1;
    cursor.DescriptorBytes(&node.descriptor);
    node.weight = cursor.Real("weight");
    cursor.EndOfLine();
    if (node.is_leaf) node.word = next_word++;
    spec.nodes.push_back(node);
  }
  return spec;
}

std::string WriteOrbSlamText(const Vocabulary& vocabulary) {
  io_internal::CheckOrbSlamShape(vocabulary, "ORB-SLAM text format");
  TreeSpec spec = vocabulary.ToSpec();
  if (!IsOrbSlamOrdered(spec)) spec = OrderForOrbSlam(spec);
  std::string out;
  out.reserve(32 + spec.nodes.size() * 160);
  AppendUnsigned(static_cast<std::uint64_t>(spec.k), &out);
  out += ' ';
  AppendUnsigned(static_cast<std::uint64_t>(spec.L), &out);
  out += "  ";
  AppendUnsigned(static_cast<std::uint64_t>(spec.scoring), &out);
  out += ' ';
  AppendUnsigned(static_cast<std::uint64_t>(spec.weighting), &out);
  out += '\n';
  for (const NodeRecord& node : spec.nodes) {
    AppendUnsigned(node.parent, &out);
    out += node.is_leaf ? " 1 " : " 0 ";
    for (std::uint8_t byte : node.descriptor) {
      AppendUnsigned(byte, &out);
      out += ' ';
    }
    // The shortest decimal that reads back as the same double: a weight DBoW2
    // printed with 6 digits is printed the same way again, and no other
    // weight loses a bit.
    double weight = node.is_leaf ? node.weight : 0.0;
    char buffer[32];
    auto result = std::to_chars(buffer, buffer + sizeof(buffer), weight);
    out.append(buffer, result.ptr);
    out += '\n';
  }
  return out;
}

}  // namespace hbrb
