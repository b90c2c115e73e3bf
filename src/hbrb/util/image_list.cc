#include "hbrb/util/image_list.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <string_view>

#include "hbrb/util/error.h"

namespace hbrb {
namespace fs = std::filesystem;

namespace {

bool IsDigit(char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; }

}  // namespace

bool IsImageFile(const std::string& path) {
  std::string extension = fs::path(path).extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (extension.size() < 2) return false;
  const std::string_view list(kImageExtensionList);
  std::size_t start = 0;
  while (start < list.size()) {
    std::size_t end = list.find(' ', start);
    if (end == std::string_view::npos) end = list.size();
    if (list.substr(start, end - start) == extension) return true;
    start = end + 1;
  }
  return false;
}

bool NaturalLess(const std::string& a, const std::string& b) {
  std::size_t i = 0;
  std::size_t j = 0;
  while (i < a.size() && j < b.size()) {
    if (IsDigit(a[i]) && IsDigit(b[j])) {
      std::size_t end_a = i;
      std::size_t end_b = j;
      while (end_a < a.size() && IsDigit(a[end_a])) ++end_a;
      while (end_b < b.size() && IsDigit(b[end_b])) ++end_b;
      std::size_t value_a = i;
      std::size_t value_b = j;
      while (value_a + 1 < end_a && a[value_a] == '0') ++value_a;
      while (value_b + 1 < end_b && b[value_b] == '0') ++value_b;
      const std::string_view digits_a(a.data() + value_a, end_a - value_a);
      const std::string_view digits_b(b.data() + value_b, end_b - value_b);
      if (digits_a.size() != digits_b.size()) return digits_a.size() < digits_b.size();
      if (digits_a != digits_b) return digits_a < digits_b;
      // Equal values: the run with fewer leading zeros first.
      if (end_a - i != end_b - j) return end_a - i < end_b - j;
      i = end_a;
      j = end_b;
    } else {
      if (a[i] != b[j]) return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

std::vector<std::string> ListImages(const std::vector<std::string>& sources) {
  std::vector<std::string> images;
  for (const std::string& source : sources) {
    std::error_code ec;
    if (fs::is_directory(source, ec)) {
      std::vector<std::string> found;
      for (fs::recursive_directory_iterator it(source, ec), end; !ec && it != end;
           it.increment(ec)) {
        if (it->is_regular_file(ec) && IsImageFile(it->path().string())) {
          found.push_back(it->path().string());
        }
      }
      if (ec) throw Error(ErrorCode::kIo, source + ": cannot list folder: " + ec.message());
      if (found.empty()) {
        throw Error(ErrorCode::kNotFound,
                    source + ": folder holds no images (" + kImageExtensionList + ")");
      }
      std::sort(found.begin(), found.end(), NaturalLess);
      images.insert(images.end(), found.begin(), found.end());
    } else if (fs::is_regular_file(source, ec)) {
      if (IsImageFile(source)) {
        images.push_back(source);
        continue;
      }
      std::ifstream in(source);
      if (!in) throw Error(ErrorCode::kIo, source + ": cannot read image list");
      const fs::path base = fs::path(source).parent_path();
      std::string line;
      std::size_t added = 0;
      while (std::getline(in, line)) {
        while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
        const std::size_t start = line.find_first_not_of(" \t");
        if (start == std::string::npos || line[start] == '#') continue;
        fs::path path = line.substr(start);
        if (path.is_relative()) path = base / path;
        images.push_back(path.string());
        ++added;
      }
      if (in.bad()) throw Error(ErrorCode::kIo, source + ": cannot read image list");
      if (added == 0) throw Error(ErrorCode::kNotFound, source + ": image list names no images");
    } else {
      throw Error(ErrorCode::kNotFound, source + ": no such folder, image or image list");
    }
  }
  return images;
}

}  // namespace hbrb
