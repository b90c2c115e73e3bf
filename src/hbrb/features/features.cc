#include "hbrb/features/features.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "hbrb/util/error.h"
#include "hbrb/util/thread_pool.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

// Border ORB-SLAM keeps free of keypoints at every level.
constexpr int kDistributedEdge = 19;
constexpr int kHalfPatch = 15;

cv::Ptr<cv::ORB> MakeOrb(const OrbOptions& o, int edge_threshold, int first_level) {
  return cv::ORB::create(o.max_features, o.scale_factor, o.levels, edge_threshold, first_level,
                         o.wta_k, o.harris_score ? cv::ORB::HARRIS_SCORE : cv::ORB::FAST_SCORE,
                         o.patch_size, o.fast_threshold);
}

// Intensity-centroid orientation in degrees over a disc of radius 15.
float IntensityCentroidAngle(const cv::Mat& image, int x, int y) {
  static const std::vector<int> kSpan = [] {
    std::vector<int> span(kHalfPatch + 1);
    for (int v = 0; v <= kHalfPatch; ++v) {
      span[v] = static_cast<int>(std::floor(std::sqrt(kHalfPatch * kHalfPatch - v * v) + 0.5));
    }
    return span;
  }();
  long m10 = 0, m01 = 0;
  for (int v = -kHalfPatch; v <= kHalfPatch; ++v) {
    const int row = y + v;
    if (row < 0 || row >= image.rows) continue;
    const std::uint8_t* p = image.ptr<std::uint8_t>(row);
    const int span = kSpan[std::abs(v)];
    for (int u = -span; u <= span; ++u) {
      const int col = x + u;
      if (col < 0 || col >= image.cols) continue;
      m10 += static_cast<long>(u) * p[col];
      m01 += static_cast<long>(v) * p[col];
    }
  }
  return cv::fastAtan2(static_cast<float>(m01), static_cast<float>(m10));
}

struct QuadNode {
  float x0, y0, x1, y1;
  std::vector<int> members;
};

// Keeps at most `target` keypoints spread over the area: splits the area into
// quadrants until there are `target` non-empty cells (or no cell can be
// split), then keeps the strongest keypoint of each cell.
std::vector<cv::KeyPoint> DistributeQuadtree(const std::vector<cv::KeyPoint>& points, float x0,
                                             float y0, float x1, float y1, int target) {
  if (points.empty() || target <= 0) return {};
  const float width = x1 - x0, height = y1 - y0;
  const int initial = std::max(1, static_cast<int>(std::lround(width / std::max(1.f, height))));
  const float step = width / initial;
  std::vector<QuadNode> cells(initial);
  for (int i = 0; i < initial; ++i) cells[i] = {x0 + step * i, y0, x0 + step * (i + 1), y1, {}};
  for (int i = 0; i < static_cast<int>(points.size()); ++i) {
    const int cell = std::clamp(static_cast<int>((points[i].pt.x - x0) / step), 0, initial - 1);
    cells[cell].members.push_back(i);
  }
  std::erase_if(cells, [](const QuadNode& n) { return n.members.empty(); });
  auto split = [&](const QuadNode& node, std::vector<QuadNode>* out) {
    const float mx = 0.5f * (node.x0 + node.x1), my = 0.5f * (node.y0 + node.y1);
    QuadNode q[4] = {{node.x0, node.y0, mx, my, {}},
                     {mx, node.y0, node.x1, my, {}},
                     {node.x0, my, mx, node.y1, {}},
                     {mx, my, node.x1, node.y1, {}}};
    for (int i : node.members) {
      const cv::Point2f& p = points[i].pt;
      q[(p.x >= mx ? 1 : 0) + (p.y >= my ? 2 : 0)].members.push_back(i);
    }
    for (QuadNode& c : q) {
      if (!c.members.empty()) out->push_back(std::move(c));
    }
  };
  auto splittable = [](const QuadNode& n) {
    return n.members.size() > 1 && n.x1 - n.x0 > 1.f && n.y1 - n.y0 > 1.f;
  };
  while (static_cast<int>(cells.size()) < target) {
    std::size_t can_split = 0;
    for (const QuadNode& n : cells) can_split += splittable(n);
    if (can_split == 0) break;
    if (static_cast<int>(cells.size() + 3 * can_split) <= target) {
      std::vector<QuadNode> next;
      for (const QuadNode& n : cells) {
        if (splittable(n)) {
          split(n, &next);
        } else {
          next.push_back(n);
        }
      }
      cells.swap(next);
      continue;
    }
    // The last round: split the most populated cells first, stop at the target.
    std::vector<std::size_t> by_size(cells.size());
    for (std::size_t i = 0; i < cells.size(); ++i) by_size[i] = i;
    std::stable_sort(by_size.begin(), by_size.end(), [&](std::size_t a, std::size_t b) {
      return cells[a].members.size() > cells[b].members.size();
    });
    std::vector<bool> replaced(cells.size(), false);
    std::vector<QuadNode> added;
    std::size_t count = cells.size();
    for (std::size_t i : by_size) {
      if (static_cast<int>(count) >= target) break;
      if (!splittable(cells[i])) continue;
      const std::size_t before = added.size();
      split(cells[i], &added);
      count += added.size() - before - 1;
      replaced[i] = true;
    }
    std::vector<QuadNode> next;
    for (std::size_t i = 0; i < cells.size(); ++i) {
      if (!replaced[i]) next.push_back(std::move(cells[i]));
    }
    for (QuadNode& n : added) next.push_back(std::move(n));
    cells.swap(next);
    break;
  }
  std::vector<cv::KeyPoint> kept;
  for (const QuadNode& n : cells) {
    int best = n.members[0];
    for (int i : n.members) {
      if (points[i].response > points[best].response) best = i;
    }
    kept.push_back(points[best]);
  }
  return kept;
}

std::vector<cv::KeyPoint> DistributedKeypoints(const cv::Mat& image, const OrbOptions& o) {
  const int levels = o.levels;
  std::vector<int> per_level(levels, 0);
  const double factor = 1.0 / o.scale_factor;
  double share = o.max_features * (1 - factor) / (1 - std::pow(factor, levels));
  int assigned = 0;
  for (int level = 0; level + 1 < levels; ++level) {
    per_level[level] = static_cast<int>(std::lround(share));
    assigned += per_level[level];
    share *= factor;
  }
  per_level[levels - 1] = std::max(o.max_features - assigned, 0);

  std::vector<cv::KeyPoint> all;
  cv::Mat level_image = image;
  for (int level = 0; level < levels; ++level) {
    const double scale = std::pow(static_cast<double>(o.scale_factor), level);
    if (level > 0) {
      const cv::Size size(static_cast<int>(std::lround(image.cols / scale)),
                          static_cast<int>(std::lround(image.rows / scale)));
      if (size.width < 2 * kDistributedEdge + 8 || size.height < 2 * kDistributedEdge + 8) break;
      cv::Mat next;
      cv::resize(level_image, next, size, 0, 0, cv::INTER_LINEAR);
      level_image = next;
    }
    const int min_x = kDistributedEdge - 3, min_y = kDistributedEdge - 3;
    const int max_x = level_image.cols - kDistributedEdge + 3;
    const int max_y = level_image.rows - kDistributedEdge + 3;
    if (max_x - min_x < 16 || max_y - min_y < 16) break;
    const int cols = std::max(1, (max_x - min_x) / o.cell_size);
    const int rows = std::max(1, (max_y - min_y) / o.cell_size);
    const int cell_w = (max_x - min_x + cols - 1) / cols;
    const int cell_h = (max_y - min_y + rows - 1) / rows;
    std::vector<cv::KeyPoint> candidates;
    for (int r = 0; r < rows; ++r) {
      const int y0 = min_y + r * cell_h;
      if (y0 >= max_y - 6) continue;
      const int y1 = std::min(y0 + cell_h + 6, max_y);
      for (int c = 0; c < cols; ++c) {
        const int x0 = min_x + c * cell_w;
        if (x0 >= max_x - 6) continue;
        const int x1 = std::min(x0 + cell_w + 6, max_x);
        const cv::Mat cell = level_image(cv::Range(y0, y1), cv::Range(x0, x1));
        std::vector<cv::KeyPoint> found;
        cv::FAST(cell, found, o.fast_threshold, true);
        if (found.empty()) cv::FAST(cell, found, o.min_fast_threshold, true);
        for (cv::KeyPoint& kp : found) {
          kp.pt.x += static_cast<float>(x0);
          kp.pt.y += static_cast<float>(y0);
          candidates.push_back(kp);
        }
      }
    }
    std::vector<cv::KeyPoint> kept =
        DistributeQuadtree(candidates, static_cast<float>(min_x), static_cast<float>(min_y),
                           static_cast<float>(max_x), static_cast<float>(max_y), per_level[level]);
    for (cv::KeyPoint& kp : kept) {
      kp.angle = IntensityCentroidAngle(level_image, cvRound(kp.pt.x), cvRound(kp.pt.y));
      kp.octave = level;
      kp.size = static_cast<float>(o.patch_size * scale);
      kp.pt.x = static_cast<float>(kp.pt.x * scale);
      kp.pt.y = static_cast<float>(kp.pt.y * scale);
      all.push_back(kp);
    }
  }
  return all;
}

ImageFeatures ExtractFromMat(const cv::Mat& source, const OrbOptions& options) {
  options.Check();
  cv::Mat enlarged;
  if (options.upscale != 1.0) {
    cv::resize(source, enlarged, cv::Size(), options.upscale, options.upscale, cv::INTER_LINEAR);
  }
  const cv::Mat& gray = options.upscale != 1.0 ? enlarged : source;
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  if (options.distribute) {
    keypoints = DistributedKeypoints(gray, options);
    MakeOrb(options, kDistributedEdge, 0)->compute(gray, keypoints, descriptors);
  } else {
    MakeOrb(options, options.edge_threshold, options.first_level)
        ->detectAndCompute(gray, cv::noArray(), keypoints, descriptors);
  }
  ImageFeatures features;
  features.width = source.cols;
  features.height = source.rows;
  if (descriptors.empty()) return features;
  if (descriptors.cols != 32 || descriptors.type() != CV_8U) {
    throw Error(ErrorCode::kUnsupported, "ORB produced descriptors of " +
                                             std::to_string(descriptors.cols) +
                                             " bytes; only 32-byte descriptors are supported");
  }
  features.descriptors.resize(static_cast<std::size_t>(descriptors.rows) * 32);
  for (int r = 0; r < descriptors.rows; ++r) {
    std::copy_n(descriptors.ptr<std::uint8_t>(r), 32, features.descriptors.data() + r * 32);
  }
  features.keypoints.reserve(keypoints.size());
  const auto to_source = static_cast<float>(1.0 / options.upscale);
  for (const cv::KeyPoint& kp : keypoints) {
    if (options.upscale == 1.0) {
      features.keypoints.push_back({kp.pt.x, kp.pt.y, kp.size, kp.angle, kp.response, kp.octave});
    } else {
      features.keypoints.push_back({kp.pt.x * to_source, kp.pt.y * to_source, kp.size * to_source,
                                    kp.angle, kp.response, kp.octave});
    }
  }
  return features;
}

}  // namespace

void OrbOptions::Check() const {
  const auto fail = [](const std::string& field, const std::string& range) {
    throw Error(ErrorCode::kInvalidArgument, "ORB options: " + field + " must be " + range);
  };
  if (max_features < 1 || max_features > (1 << 20)) fail("max_features", "1 to 1048576");
  if (!(scale_factor > 1.0f && scale_factor <= 16.0f)) fail("scale_factor", "above 1, at most 16");
  if (levels < 1 || levels > 32) fail("levels", "1 to 32");
  if (edge_threshold < 0 || edge_threshold > (1 << 16)) fail("edge_threshold", "0 to 65536");
  if (first_level < 0 || first_level > 32) fail("first_level", "0 to 32");
  if (wta_k < 2 || wta_k > 4) fail("wta_k", "2, 3 or 4");
  if (patch_size < 2 || patch_size > (1 << 16)) fail("patch_size", "2 to 65536");
  if (fast_threshold < 0 || fast_threshold > 255) fail("fast_threshold", "0 to 255");
  if (min_fast_threshold < 0 || min_fast_threshold > 255) fail("min_fast_threshold", "0 to 255");
  if (cell_size < 8 || cell_size > (1 << 16)) fail("cell_size", "8 to 65536");
  if (!(upscale >= 1.0 && upscale <= 8.0)) fail("upscale", "1 to 8");
}

ImageFeatures ExtractOrb(const std::uint8_t* gray, int width, int height, std::size_t stride,
                         const OrbOptions& options) {
  if (width <= 0 || height <= 0 || gray == nullptr) {
    throw Error(ErrorCode::kInvalidArgument, "ExtractOrb: empty image");
  }
  const cv::Mat image(height, width, CV_8UC1, const_cast<std::uint8_t*>(gray), stride);
  return ExtractFromMat(image, options);
}

ImageFeatures ExtractOrbFromFile(const std::string& path, const OrbOptions& options) {
  if (!fs::exists(path)) throw Error(ErrorCode::kNotFound, path + ": no such image");
  cv::Mat image;
  try {
    image = cv::imread(path, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    throw Error(ErrorCode::kCorrupt, path + ": cannot decode image: " + e.what());
  }
  if (image.empty()) throw Error(ErrorCode::kCorrupt, path + ": cannot decode image");
  return ExtractFromMat(image, options);
}

TrainingSet ExtractTrainingSet(const std::vector<std::string>& paths, const OrbOptions& options,
                               int threads, ExtractionReport* report,
                               const std::function<void(std::size_t, std::size_t)>& progress) {
  options.Check();
  const auto start = std::chrono::steady_clock::now();
  struct Outcome {
    std::vector<std::uint8_t> descriptors;
    std::string error;
  };
  std::vector<Outcome> outcomes(paths.size());
  const int saved_threads = cv::getNumThreads();
  cv::setNumThreads(1);
  std::mutex progress_mutex;
  std::size_t done = 0;
  try {
    ThreadPool pool(threads);
    pool.For(paths.size(), [&](std::size_t i) {
      try {
        outcomes[i].descriptors = ExtractOrbFromFile(paths[i], options).descriptors;
      } catch (const Error& e) {
        outcomes[i].error = e.what();
      } catch (const cv::Exception& e) {
        outcomes[i].error = paths[i] + ": " + e.what();
      }
      std::lock_guard<std::mutex> lock(progress_mutex);
      ++done;
      if (progress) progress(done, paths.size());
    });
  } catch (...) {
    cv::setNumThreads(saved_threads);
    throw;
  }
  cv::setNumThreads(saved_threads);
  TrainingSet set;
  ExtractionReport local;
  ExtractionReport& r = report != nullptr ? *report : local;
  r = ExtractionReport();
  r.images_listed = paths.size();
  std::size_t total = 0;
  for (const Outcome& o : outcomes) total += o.descriptors.size();
  set.descriptors.reserve(total);
  for (std::size_t i = 0; i < paths.size(); ++i) {
    Outcome& o = outcomes[i];
    if (!o.error.empty()) {
      r.skipped.push_back(o.error);
      continue;
    }
    if (o.descriptors.empty()) {
      ++r.images_without_features;
      continue;
    }
    set.AddImage(o.descriptors.data(), o.descriptors.size() / 32, paths[i]);
    ++r.images_used;
    o.descriptors = {};
  }
  r.descriptors = set.size();
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return set;
}

}  // namespace hbrb
