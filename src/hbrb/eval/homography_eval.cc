#include "hbrb/eval/homography_eval.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/core.hpp>
#include <random>
#include <system_error>
#include <unordered_map>

#include "hbrb/util/error.h"
#include "hbrb/util/image_list.h"
#include "hbrb/util/thread_pool.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

constexpr const char* kLayoutHint =
    "a sequence folder holds images 1..N (named k.EXT or imgk.EXT) and, for every image k >= 2, "
    "the homography from image 1 to image k as H_1_k (HPatches) or H1tokp (Oxford): 9 numbers, "
    "row-major";

bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

double Determinant(const Homography& h) {
  return h[0] * (h[4] * h[8] - h[5] * h[7]) - h[1] * (h[3] * h[8] - h[5] * h[6]) +
         h[2] * (h[3] * h[7] - h[4] * h[6]);
}

// The k of an image named "k.EXT" or "imgk.EXT" (k a decimal number without
// sign), 0 for any other name.
int ImageIndex(const fs::path& path) {
  std::string stem = path.stem().string();
  if (stem.size() > 3 && (stem.compare(0, 3, "img") == 0 || stem.compare(0, 3, "IMG") == 0)) {
    stem = stem.substr(3);
  }
  if (stem.empty() || stem.size() > 6 ||
      stem.find_first_not_of("0123456789") != std::string::npos) {
    return 0;
  }
  return std::stoi(stem);
}

// Keypoints bucketed by square cells of the match radius, for neighbours
// within one radius.
class PointGrid {
 public:
  PointGrid(const std::vector<cv::Point2d>& points, const std::vector<bool>& usable, double cell)
      : points_(points), cell_(cell) {
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (usable[i]) cells_[Key(points[i].x, points[i].y)].push_back(static_cast<std::uint32_t>(i));
    }
  }

  // The lowest-distance point within `radius` of p that `accept`s, ties to
  // the lower index; -1 if none.
  template <typename Accept>
  std::int64_t Nearest(const cv::Point2d& p, double radius, const Accept& accept) const {
    std::int64_t best = -1;
    double best_d2 = radius * radius;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const auto it = cells_.find(Key(p.x + dx * cell_, p.y + dy * cell_));
        if (it == cells_.end()) continue;
        for (const std::uint32_t j : it->second) {
          const double ex = points_[j].x - p.x, ey = points_[j].y - p.y;
          const double d2 = ex * ex + ey * ey;
          if (d2 > best_d2 || (d2 == best_d2 && best >= 0 && j > best)) continue;
          if (!accept(j)) continue;
          best_d2 = d2;
          best = j;
        }
      }
    }
    return best;
  }

 private:
  std::int64_t Key(double x, double y) const {
    const std::int64_t gx = static_cast<std::int64_t>(std::floor(x / cell_)) + (1 << 24);
    const std::int64_t gy = static_cast<std::int64_t>(std::floor(y / cell_)) + (1 << 24);
    return gy * (std::int64_t{1} << 32) + gx;
  }

  const std::vector<cv::Point2d>& points_;
  const double cell_;
  std::unordered_map<std::int64_t, std::vector<std::uint32_t>> cells_;
};

}  // namespace

Homography ParseHomography(const std::string& text, const std::string& source) {
  Homography h{};
  std::size_t count = 0;
  int line = 1;
  std::size_t at = 0;
  while (at < text.size()) {
    if (IsSpace(text[at])) {
      line += text[at] == '\n';
      ++at;
      continue;
    }
    std::size_t end = at;
    while (end < text.size() && !IsSpace(text[end])) ++end;
    // The token as shown in messages: at most 40 bytes, unprintable ones as '?'.
    std::string token = text.substr(at, std::min<std::size_t>(end - at, 40));
    for (char& c : token) {
      if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
    }
    if (count == 9) {
      throw Error(ErrorCode::kCorrupt, source + ": line " + std::to_string(line) +
                                           ": more than 9 numbers (a homography is 3x3)");
    }
    double value = 0;
    const char* first = text.data() + at;
    // from_chars takes no leading '+'; a sign of its own is accepted here.
    if (*first == '+' && end - at > 1 && first[1] != '-') ++first;
    const auto [stop, error] = std::from_chars(first, text.data() + end, value);
    if (error != std::errc() || stop != text.data() + end || !std::isfinite(value)) {
      throw Error(ErrorCode::kCorrupt, source + ": line " + std::to_string(line) + ": '" + token +
                                           "' is not a finite number");
    }
    h[count++] = value;
    at = end;
  }
  if (count != 9) {
    throw Error(ErrorCode::kCorrupt,
                source + ": " + std::to_string(count) + " numbers, expected 9 (3x3, row-major)");
  }
  double norm = 0;
  for (const double v : h) norm += v * v;
  norm = std::sqrt(norm);
  if (norm == 0 || !(std::abs(Determinant(h)) > 1e-12 * norm * norm * norm)) {
    throw Error(ErrorCode::kCorrupt,
                source +
                    ": singular homography (determinant 0): it maps image 1 onto a line or "
                    "a point; write the matrix from image 1 to this image");
  }
  return h;
}

Homography ReadHomography(const std::string& path) {
  std::error_code error;
  if (!fs::exists(path, error)) throw Error(ErrorCode::kNotFound, path + ": no such file");
  if (!fs::is_regular_file(path, error)) {
    throw Error(ErrorCode::kIo, path + ": not a regular file");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::kIo, path + ": cannot open");
  std::string text(kMaxHomographyFileBytes + 1, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (in.bad()) throw Error(ErrorCode::kIo, path + ": read failed");
  text.resize(static_cast<std::size_t>(in.gcount()));
  if (text.size() > kMaxHomographyFileBytes) {
    throw Error(ErrorCode::kResourceExhausted, path + ": larger than " +
                                                   std::to_string(kMaxHomographyFileBytes) +
                                                   " bytes; a homography file holds 9 numbers");
  }
  return ParseHomography(text, path);
}

bool MapPoint(const Homography& h, double x, double y, double* mapped_x, double* mapped_y,
              double* scale) {
  const double w = h[6] * x + h[7] * y + h[8];
  if (!(w > 1e-12)) return false;
  const double u = (h[0] * x + h[1] * y + h[2]) / w;
  const double v = (h[3] * x + h[4] * y + h[5]) / w;
  if (!std::isfinite(u) || !std::isfinite(v)) return false;
  *mapped_x = u;
  *mapped_y = v;
  if (scale != nullptr) {
    const double jxx = (h[0] - u * h[6]) / w, jxy = (h[1] - u * h[7]) / w;
    const double jyx = (h[3] - v * h[6]) / w, jyy = (h[4] - v * h[7]) / w;
    *scale = std::sqrt(std::abs(jxx * jyy - jxy * jyx));
  }
  return true;
}

HomographySequence ReadHomographySequence(const std::string& folder) {
  std::error_code error;
  if (!fs::exists(folder, error)) {
    throw Error(ErrorCode::kNotFound, folder + ": no such sequence folder (" + kLayoutHint + ")");
  }
  if (!fs::is_directory(folder, error)) {
    throw Error(
        ErrorCode::kInvalidArgument,
        folder + ": not a folder; --homographies takes sequence folders (" + kLayoutHint + ")");
  }
  std::vector<std::string> images;
  try {
    images = ListImages({folder});
  } catch (const Error& e) {
    if (e.code() != ErrorCode::kNotFound) throw;
    images.clear();
  }
  const fs::path base(folder);
  std::map<int, std::string> by_index;
  for (const std::string& image : images) {
    const fs::path path(image);
    if (!fs::equivalent(path.parent_path(), base, error)) {
      continue;  // Sequences are flat; images in subfolders are not theirs.
    }
    const int k = ImageIndex(path);
    if (k <= 0) continue;
    const auto [it, added] = by_index.emplace(k, image);
    if (!added) {
      throw Error(ErrorCode::kInvalidArgument, folder + ": two images numbered " +
                                                   std::to_string(k) + " (" + it->second + " and " +
                                                   image + "); keep one of them");
    }
  }
  if (by_index.size() < 2) {
    throw Error(ErrorCode::kInvalidArgument,
                folder + ": " + std::to_string(by_index.size()) +
                    " numbered image(s) found, a sequence needs at least 2 (" + kLayoutHint + ")");
  }
  if (by_index.begin()->first != 1) {
    throw Error(ErrorCode::kNotFound, folder +
                                          ": no image 1 (1.EXT or img1.EXT), the reference "
                                          "every homography starts from (" +
                                          kLayoutHint + ")");
  }
  HomographySequence sequence;
  sequence.folder = folder;
  sequence.name = base.lexically_normal().filename().string();
  if (sequence.name.empty())
    sequence.name = base.lexically_normal().parent_path().filename().string();
  sequence.reference = by_index.begin()->second;
  for (auto it = std::next(by_index.begin()); it != by_index.end(); ++it) {
    const int k = it->first;
    const std::string hpatches = (base / ("H_1_" + std::to_string(k))).string();
    const std::string oxford = (base / ("H1to" + std::to_string(k) + "p")).string();
    const bool has_hpatches = fs::exists(hpatches, error);
    const bool has_oxford = fs::exists(oxford, error);
    if (!has_hpatches && !has_oxford) {
      throw Error(ErrorCode::kNotFound,
                  hpatches + ": missing (nor is there " + oxford + "): image " + it->second +
                      " needs the homography from image 1 to it; add the file or remove the image");
    }
    HomographyView view;
    view.index = k;
    view.image = it->second;
    view.homography_file = has_hpatches ? hpatches : oxford;
    view.h = ReadHomography(view.homography_file);
    sequence.views.push_back(std::move(view));
  }
  return sequence;
}

double HomographyEvalOptions::ScaleRatio() const {
  return max_scale_ratio == 0 ? 1.25 * static_cast<double>(orb.scale_factor) : max_scale_ratio;
}

void HomographyEvalOptions::Check() const {
  if (!(match_radius >= 0.1) || !(match_radius <= 1000)) {
    throw Error(ErrorCode::kInvalidArgument, "match_radius " + std::to_string(match_radius) +
                                                 " out of range [0.1, 1000] pixels");
  }
  if (max_scale_ratio != 0 &&
      (!(max_scale_ratio >= 1) || !std::isfinite(max_scale_ratio) || max_scale_ratio > 100)) {
    throw Error(ErrorCode::kInvalidArgument, "max_scale_ratio " + std::to_string(max_scale_ratio) +
                                                 " out of range: 0 (follow the ORB scale "
                                                 "factor) or [1, 100]");
  }
  if (random_pairs < 1 || random_pairs > (std::size_t{1} << 32)) {
    throw Error(ErrorCode::kInvalidArgument,
                "random_pairs " + std::to_string(random_pairs) + " out of range 1..2^32");
  }
  if (threads < 0) {
    throw Error(ErrorCode::kInvalidArgument, "threads " + std::to_string(threads) + " < 0");
  }
}

std::vector<std::pair<std::uint32_t, std::uint32_t>> MatchUnderHomography(
    const std::vector<Keypoint>& a, const std::vector<Keypoint>& b, const Homography& h, int width,
    int height, const HomographyEvalOptions& options) {
  std::vector<cv::Point2d> mapped(a.size());
  std::vector<double> scale(a.size(), 0);
  std::vector<bool> inside(a.size(), false);
  for (std::size_t i = 0; i < a.size(); ++i) {
    double u = 0, v = 0;
    if (!MapPoint(h, a[i].x, a[i].y, &u, &v, &scale[i])) continue;
    mapped[i] = {u, v};
    inside[i] = u >= 0 && v >= 0 && u < width && v < height;
  }
  std::vector<cv::Point2d> targets(b.size());
  for (std::size_t j = 0; j < b.size(); ++j) targets[j] = {b[j].x, b[j].y};
  const double radius = options.match_radius;
  const double scale_ratio = options.ScaleRatio();
  const PointGrid target_grid(targets, std::vector<bool>(b.size(), true), radius);
  const PointGrid source_grid(mapped, inside, radius);
  auto consistent = [&](std::size_t i, std::size_t j) {
    const double expected = a[i].size * scale[i];
    if (!(expected > 0) || !(b[j].size > 0)) return false;
    const double ratio = b[j].size / expected;
    return ratio <= scale_ratio && ratio * scale_ratio >= 1;
  };
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (!inside[i]) continue;
    const std::int64_t j =
        target_grid.Nearest(mapped[i], radius, [&](std::uint32_t t) { return consistent(i, t); });
    if (j < 0) continue;
    const std::int64_t back =
        source_grid.Nearest(targets[j], radius, [&](std::uint32_t s) { return consistent(s, j); });
    if (back != static_cast<std::int64_t>(i)) continue;
    pairs.push_back({static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)});
  }
  return pairs;
}

std::vector<HomographySequenceSet> PrepareHomographySets(
    const std::vector<HomographySequence>& sequences, const HomographyEvalOptions& options) {
  options.Check();
  struct Job {
    std::size_t sequence;
    int view;  // -1: the reference.
    const std::string* path;
  };
  std::vector<Job> jobs;
  std::vector<HomographySequenceSet> sets(sequences.size());
  for (std::size_t s = 0; s < sequences.size(); ++s) {
    sets[s].name = sequences[s].name;
    sets[s].folder = sequences[s].folder;
    sets[s].views.resize(sequences[s].views.size());
    jobs.push_back({s, -1, &sequences[s].reference});
    for (std::size_t v = 0; v < sequences[s].views.size(); ++v) {
      sets[s].views[v].index = sequences[s].views[v].index;
      jobs.push_back({s, static_cast<int>(v), &sequences[s].views[v].image});
    }
  }
  std::vector<std::array<int, 2>> sizes(jobs.size());
  const int saved_threads = cv::getNumThreads();
  cv::setNumThreads(1);
  try {
    ThreadPool pool(options.threads);
    pool.For(jobs.size(), [&](std::size_t n) {
      const Job& job = jobs[n];
      ImageFeatures features = ExtractOrbFromFile(*job.path, options.orb);
      sizes[n][0] = features.width;
      sizes[n][1] = features.height;
      if (job.view < 0) {
        sets[job.sequence].reference = std::move(features);
      } else {
        sets[job.sequence].views[static_cast<std::size_t>(job.view)].features = std::move(features);
      }
    });
  } catch (...) {
    cv::setNumThreads(saved_threads);
    throw;
  }
  cv::setNumThreads(saved_threads);
  std::size_t job = 0;
  for (std::size_t s = 0; s < sequences.size(); ++s) {
    HomographySequenceSet& set = sets[s];
    ++job;  // The reference.
    const std::size_t views = set.views.size();
    const std::size_t random_per_view = std::max<std::size_t>(1, options.random_pairs / views);
    for (std::size_t v = 0; v < views; ++v, ++job) {
      HomographyViewSet& view = set.views[v];
      view.true_pairs =
          MatchUnderHomography(set.reference.keypoints, view.features.keypoints,
                               sequences[s].views[v].h, sizes[job][0], sizes[job][1], options);
      const std::size_t na = set.reference.keypoints.size();
      const std::size_t nb = view.features.keypoints.size();
      if (na == 0 || nb == 0) continue;
      std::mt19937_64 rng(options.seed * 0x9E3779B97F4A7C15ull + s * 1000003ull + v);
      view.random_pairs.reserve(random_per_view);
      for (std::size_t p = 0; p < random_per_view; ++p) {
        const auto i = static_cast<std::uint32_t>(rng() % na);
        const auto j = static_cast<std::uint32_t>(rng() % nb);
        view.random_pairs.push_back({i, j});
      }
    }
  }
  return sets;
}

void WordAgreement::Add(const WordAgreement& other) {
  true_pairs += other.true_pairs;
  random_pairs += other.random_pairs;
  for (int l = 0; l < kHomographyLevels; ++l) {
    same_true[l] += other.same_true[l];
    same_random[l] += other.same_random[l];
  }
  levels = std::max(levels, other.levels);
}

std::optional<double> WordAgreement::repeatability(int level) const {
  if (level < 0 || level >= levels || true_pairs == 0) return std::nullopt;
  return static_cast<double>(same_true[level]) / static_cast<double>(true_pairs);
}

std::optional<double> WordAgreement::collision(int level) const {
  if (level < 0 || level >= levels || random_pairs == 0) return std::nullopt;
  return static_cast<double>(same_random[level]) / static_cast<double>(random_pairs);
}

HomographyEvalResult EvaluateHomographies(const Vocabulary& vocabulary,
                                          const std::vector<HomographySequenceSet>& sets) {
  HomographyEvalResult result;
  result.L = vocabulary.L();
  const int levels = std::min(kHomographyLevels, result.L);
  result.total.levels = levels;
  // Per keypoint, the word (level 0) and the node ids 1 and 2 levels up.
  auto quantize = [&](const ImageFeatures& features) {
    const std::size_t n = features.keypoints.size();
    std::array<std::vector<std::uint32_t>, kHomographyLevels> ids;
    std::vector<WordId> words(n);
    vocabulary.Quantize(features.descriptors.data(), n, words.data());
    ids[0].assign(words.begin(), words.end());
    for (int level = 1; level < levels; ++level) {
      std::vector<NodeId> nodes(n);
      vocabulary.Quantize(features.descriptors.data(), n, words.data(), nodes.data(), level);
      ids[level].assign(nodes.begin(), nodes.end());
    }
    return ids;
  };
  for (const HomographySequenceSet& set : sets) {
    HomographySequenceResult sequence;
    sequence.name = set.name;
    sequence.reference_keypoints = set.reference.keypoints.size();
    sequence.total.levels = levels;
    const auto reference = quantize(set.reference);
    for (const HomographyViewSet& view : set.views) {
      HomographyViewResult out;
      out.index = view.index;
      out.keypoints = view.features.keypoints.size();
      out.agreement.levels = levels;
      const auto ids = quantize(view.features);
      out.agreement.true_pairs = view.true_pairs.size();
      out.agreement.random_pairs = view.random_pairs.size();
      for (int level = 0; level < levels; ++level) {
        for (const auto& [i, j] : view.true_pairs) {
          out.agreement.same_true[level] += reference[level][i] == ids[level][j];
        }
        for (const auto& [i, j] : view.random_pairs) {
          out.agreement.same_random[level] += reference[level][i] == ids[level][j];
        }
      }
      sequence.total.Add(out.agreement);
      sequence.views.push_back(out);
    }
    result.total.Add(sequence.total);
    result.sequences.push_back(std::move(sequence));
  }
  return result;
}

}  // namespace hbrb
