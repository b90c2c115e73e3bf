#include "hbrb/client/images.h"

#include <algorithm>
#include <filesystem>

#include "hbrb/client/client.h"
#include "hbrb/features/features.h"
#include "hbrb/util/error.h"

namespace hbrb::client {
namespace {

// Compares runs of digits by value and everything else character by character.
bool NaturalLess(const std::string& a, const std::string& b) {
  std::size_t i = 0;
  std::size_t j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) &&
        std::isdigit(static_cast<unsigned char>(b[j]))) {
      std::size_t end_a = i;
      std::size_t end_b = j;
      while (end_a < a.size() && std::isdigit(static_cast<unsigned char>(a[end_a]))) ++end_a;
      while (end_b < b.size() && std::isdigit(static_cast<unsigned char>(b[end_b]))) ++end_b;
      const std::string run_a = a.substr(i, end_a - i);
      const std::string run_b = b.substr(j, end_b - j);
      const std::size_t skip_a = std::min(run_a.find_first_not_of('0'), run_a.size());
      const std::size_t skip_b = std::min(run_b.find_first_not_of('0'), run_b.size());
      const std::string value_a = run_a.substr(skip_a);
      const std::string value_b = run_b.substr(skip_b);
      if (value_a.size() != value_b.size()) return value_a.size() < value_b.size();
      if (value_a != value_b) return value_a < value_b;
      i = end_a;
      j = end_b;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

}  // namespace

std::vector<std::string> ListImageFiles(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(ErrorCode::kNotFound, path + ": no such file or folder");
  if (!fs::is_directory(path, ec)) return {path};
  std::vector<std::string> files;
  for (const auto& entry : fs::directory_iterator(path, ec)) {
    if (!entry.is_regular_file()) continue;
    std::string extension = entry.path().extension().string();
    std::transform(extension.begin(), extension.end(), extension.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    static const char* const kImageExtensions[] = {".jpg", ".jpeg", ".png", ".bmp",
                                                   ".pgm", ".ppm",  ".tif", ".tiff"};
    if (std::find(std::begin(kImageExtensions), std::end(kImageExtensions), extension) !=
        std::end(kImageExtensions)) {
      files.push_back(entry.path().string());
    }
  }
  if (files.empty()) throw Error(ErrorCode::kNotFound, path + ": folder holds no images");
  // Natural order, so that frame 10 follows frame 9.
  std::sort(files.begin(), files.end(), NaturalLess);
  return files;
}

namespace {
ImageFeatures ExtractImage(const std::string& path, int max_features) {
  OrbOptions options;
  options.max_features = max_features;
  return ExtractOrbFromFile(path, options);
}
}  // namespace

std::vector<std::uint8_t> ImageDescriptors(const std::string& path, int max_features) {
  return ExtractImage(path, max_features).descriptors;
}

Frame ImageFrame(const std::string& path, int max_features) {
  ImageFeatures features = ExtractImage(path, max_features);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

}  // namespace hbrb::client
