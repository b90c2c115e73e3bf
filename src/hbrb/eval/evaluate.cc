#include "hbrb/eval/evaluate.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <unordered_map>

#include "hbrb/core/scoring.h"
#include "hbrb/util/error.h"
#include "hbrb/util/thread_pool.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct ImageOutcome {
  ImageFeatures original;
  ImageFeatures revisit;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;  // Local indices.
  bool ok = false;
};

// The revisit's homography: rotation, scale and a little translation about
// the centre, then perspective.
cv::Matx33d RandomHomography(int width, int height, const EvalOptions& o, cv::RNG* rng) {
  const double pi = std::acos(-1.0);
  const double angle = rng->uniform(-o.max_rotation_degrees, o.max_rotation_degrees) * pi / 180.0;
  const double scale = rng->uniform(o.min_scale, o.max_scale);
  const double size = std::max(width, height);
  const double px = rng->uniform(-0.5, 0.5) * o.perspective / size;
  const double py = rng->uniform(-0.5, 0.5) * o.perspective / size;
  const double tx = rng->uniform(-0.05, 0.05) * width;
  const double ty = rng->uniform(-0.05, 0.05) * height;
  const double cx = width / 2.0, cy = height / 2.0;
  const cv::Matx33d to_centre(1, 0, -cx, 0, 1, -cy, 0, 0, 1);
  const cv::Matx33d back(1, 0, cx + tx, 0, 1, cy + ty, 0, 0, 1);
  const cv::Matx33d similarity(scale * std::cos(angle), -scale * std::sin(angle), 0,
                               scale * std::sin(angle), scale * std::cos(angle), 0, 0, 0, 1);
  const cv::Matx33d projective(1, 0, 0, 0, 1, 0, px, py, 1);
  return back * projective * similarity * to_centre;
}

cv::Mat RenderRevisit(const cv::Mat& gray, const cv::Matx33d& h, const EvalOptions& o,
                      cv::RNG* rng) {
  cv::Mat warped;
  cv::warpPerspective(gray, warped, cv::Mat(h), gray.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                      cv::Scalar(0));
  const double sigma = rng->uniform(0.0, o.max_blur_sigma);
  if (sigma > 0.2) cv::GaussianBlur(warped, warped, cv::Size(0, 0), sigma);
  const double gain = rng->uniform(1.0 - o.contrast_range, 1.0 + o.contrast_range);
  const double offset = rng->uniform(-o.max_brightness, o.max_brightness);
  cv::Mat noisy;
  warped.convertTo(noisy, CV_32F, gain, offset);
  if (o.noise_sigma > 0) {
    cv::Mat noise(noisy.size(), CV_32F);
    rng->fill(noise, cv::RNG::NORMAL, 0.0, o.noise_sigma);
    noisy += noise;
  }
  noisy.convertTo(warped, CV_8U);
  const int quality = rng->uniform(o.min_jpeg_quality, o.max_jpeg_quality + 1);
  std::vector<std::uint8_t> jpeg;
  cv::imencode(".jpg", warped, jpeg, {cv::IMWRITE_JPEG_QUALITY, quality});
  return cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
}

// Mutual nearest keypoints within `radius` after mapping the original's by h.
std::vector<std::pair<std::uint32_t, std::uint32_t>> Correspondences(
    const std::vector<Keypoint>& original, const std::vector<Keypoint>& revisit,
    const cv::Matx33d& h, double radius, int width, int height) {
  std::vector<cv::Point2d> mapped(original.size());
  for (std::size_t i = 0; i < original.size(); ++i) {
    const cv::Vec3d p = h * cv::Vec3d(original[i].x, original[i].y, 1.0);
    mapped[i] = p[2] > 1e-9 ? cv::Point2d(p[0] / p[2], p[1] / p[2]) : cv::Point2d(-1e9, -1e9);
  }
  const double cell = std::max(radius, 1.0);
  auto key = [&](double x, double y) {
    const std::int64_t gx = static_cast<std::int64_t>(std::floor(x / cell)) + (1 << 20);
    const std::int64_t gy = static_cast<std::int64_t>(std::floor(y / cell)) + (1 << 20);
    return gy * (std::int64_t{1} << 32) + gx;
  };
  auto build = [&](const std::vector<cv::Point2d>& points) {
    std::unordered_map<std::int64_t, std::vector<std::uint32_t>> grid;
    for (std::size_t i = 0; i < points.size(); ++i) {
      grid[key(points[i].x, points[i].y)].push_back(static_cast<std::uint32_t>(i));
    }
    return grid;
  };
  std::vector<cv::Point2d> targets(revisit.size());
  for (std::size_t j = 0; j < revisit.size(); ++j) targets[j] = {revisit[j].x, revisit[j].y};
  const auto target_grid = build(targets);
  const auto source_grid = build(mapped);
  auto nearest = [&](const cv::Point2d& p, const std::vector<cv::Point2d>& points,
                     const std::unordered_map<std::int64_t, std::vector<std::uint32_t>>& grid) {
    std::int64_t best = -1;
    double best_d2 = radius * radius;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        auto it = grid.find(key(p.x + dx * cell, p.y + dy * cell));
        if (it == grid.end()) continue;
        for (std::uint32_t j : it->second) {
          const double ex = points[j].x - p.x, ey = points[j].y - p.y;
          const double d2 = ex * ex + ey * ey;
          if (d2 <= best_d2 && (best < 0 || d2 < best_d2 || j < best)) {
            best_d2 = d2;
            best = j;
          }
        }
      }
    }
    return best;
  };
  std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;
  for (std::size_t i = 0; i < mapped.size(); ++i) {
    const cv::Point2d& p = mapped[i];
    if (p.x < 0 || p.y < 0 || p.x >= width || p.y >= height) continue;
    const std::int64_t j = nearest(p, targets, target_grid);
    if (j < 0) continue;
    if (nearest(targets[j], mapped, source_grid) != static_cast<std::int64_t>(i)) continue;
    pairs.push_back({static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)});
  }
  return pairs;
}

// Per-chunk parallel quantisation.
void QuantizeAll(const Vocabulary& vocabulary, const TrainingSet& set, int levelsup,
                 std::vector<WordId>* words, std::vector<NodeId>* nodes, ThreadPool* pool) {
  const std::size_t n = set.size();
  words->resize(n);
  if (nodes != nullptr) nodes->resize(n);
  constexpr std::size_t kChunk = 8192;
  pool->For((n + kChunk - 1) / kChunk, [&](std::size_t c) {
    const std::size_t begin = c * kChunk, end = std::min(n, begin + kChunk);
    vocabulary.Quantize(set.descriptors.data() + begin * 32, end - begin, words->data() + begin,
                        nodes != nullptr ? nodes->data() + begin : nullptr, levelsup);
  });
}

std::vector<BowVector> BowVectors(const Vocabulary& vocabulary, const TrainingSet& set,
                                  ThreadPool* pool) {
  std::vector<BowVector> bows(set.num_images());
  pool->For(bows.size(), [&](std::size_t i) {
    const std::size_t begin = set.image_offsets[i];
    vocabulary.Transform(set.descriptors.data() + begin * 32, set.image_offsets[i + 1] - begin,
                         &bows[i]);
  });
  return bows;
}

}  // namespace

EvalSet PrepareEvalSet(const std::vector<std::string>& images,
                       const std::vector<std::string>& distractors, const EvalOptions& options) {
  const auto start = Clock::now();
  std::vector<ImageOutcome> outcomes(images.size());
  const int saved_threads = cv::getNumThreads();
  cv::setNumThreads(1);
  {
    ThreadPool pool(options.threads);
    pool.For(images.size(), [&](std::size_t i) {
      cv::Mat gray = cv::imread(images[i], cv::IMREAD_GRAYSCALE);
      if (gray.empty()) return;
      cv::RNG rng(options.seed * 1000003ull + i);
      const cv::Matx33d h = RandomHomography(gray.cols, gray.rows, options, &rng);
      const cv::Mat revisit = RenderRevisit(gray, h, options, &rng);
      ImageOutcome& o = outcomes[i];
      o.original = ExtractOrb(gray.data, gray.cols, gray.rows, gray.step, options.orb);
      o.revisit = ExtractOrb(revisit.data, revisit.cols, revisit.rows, revisit.step, options.orb);
      if (o.original.keypoints.empty() || o.revisit.keypoints.empty()) return;
      o.pairs = Correspondences(o.original.keypoints, o.revisit.keypoints, h, options.match_radius,
                                gray.cols, gray.rows);
      o.ok = true;
    });
  }
  cv::setNumThreads(saved_threads);
  EvalSet set;
  for (std::size_t i = 0; i < outcomes.size(); ++i) {
    ImageOutcome& o = outcomes[i];
    if (!o.ok) continue;
    const std::size_t base_original = set.originals.size();
    const std::size_t base_revisit = set.revisits.size();
    set.originals.AddImage(o.original.descriptors.data(), o.original.keypoints.size(), images[i]);
    set.revisits.AddImage(o.revisit.descriptors.data(), o.revisit.keypoints.size(), images[i]);
    for (const auto& [a, b] : o.pairs) {
      set.true_pairs.push_back({static_cast<std::uint32_t>(base_original + a),
                                static_cast<std::uint32_t>(base_revisit + b)});
    }
    o = ImageOutcome();
  }
  if (set.originals.num_images() < 2) {
    throw Error(ErrorCode::kInvalidArgument,
                "evaluation needs at least 2 readable held-out images with features");
  }
  if (!distractors.empty()) {
    set.distractors = ExtractTrainingSet(distractors, options.orb, options.threads, nullptr);
  }
  std::mt19937_64 rng(options.seed ^ 0x5EEDull);
  const std::size_t images_count = set.originals.num_images();
  for (std::size_t p = 0; p < options.random_pairs; ++p) {
    const std::size_t a = rng() % set.originals.size();
    const std::size_t image_a =
        static_cast<std::size_t>(std::upper_bound(set.originals.image_offsets.begin(),
                                                  set.originals.image_offsets.end(), a) -
                                 set.originals.image_offsets.begin() - 1);
    std::size_t image_b = rng() % (images_count - 1);
    if (image_b >= image_a) ++image_b;
    const std::size_t begin = set.revisits.image_offsets[image_b];
    const std::size_t count = set.revisits.image_offsets[image_b + 1] - begin;
    const std::size_t b = begin + rng() % count;
    set.random_pairs.push_back({static_cast<std::uint32_t>(a), static_cast<std::uint32_t>(b)});
  }
  set.seconds = SecondsSince(start);
  return set;
}

EvalResult EvaluateVocabulary(const Vocabulary& vocabulary, const EvalSet& set,
                              const EvalOptions& options) {
  const auto start = Clock::now();
  ThreadPool pool(options.threads);
  EvalResult r;
  const int L = vocabulary.L();
  r.words = vocabulary.num_words();
  r.dead_words = vocabulary.Stats().dead_words;

  const TreeSpec spec = vocabulary.ToSpec();
  std::vector<Descriptor> word_descriptor(r.words);
  for (const NodeRecord& node : spec.nodes) {
    if (node.is_leaf) word_descriptor[node.word] = node.descriptor;
  }

  std::vector<WordId> original_words, revisit_words;
  QuantizeAll(vocabulary, set.originals, 0, &original_words, nullptr, &pool);
  QuantizeAll(vocabulary, set.revisits, 0, &revisit_words, nullptr, &pool);

  std::uint64_t distortion = 0;
  std::vector<std::uint32_t> occupancy(r.words, 0);
  for (std::size_t i = 0; i < set.originals.size(); ++i) {
    distortion += static_cast<std::uint64_t>(HammingDistance(
        set.originals.descriptors.data() + i * 32, word_descriptor[original_words[i]].data()));
    ++occupancy[original_words[i]];
  }
  const double n = static_cast<double>(set.originals.size());
  r.mean_distortion = static_cast<double>(distortion) / n;
  std::size_t unused = 0;
  for (std::uint32_t c : occupancy) {
    if (c == 0) {
      ++unused;
      continue;
    }
    const double p = c / n;
    r.occupancy_entropy_bits -= p * std::log2(p);
  }
  r.unused_word_share = static_cast<double>(unused) / static_cast<double>(r.words);

  auto share = [](const std::vector<std::pair<std::uint32_t, std::uint32_t>>& pairs,
                  const std::vector<std::uint32_t>& a, const std::vector<std::uint32_t>& b) {
    if (pairs.empty()) return 0.0;
    std::size_t same = 0;
    for (const auto& [i, j] : pairs) same += a[i] == b[j];
    return static_cast<double>(same) / static_cast<double>(pairs.size());
  };
  r.true_pairs = set.true_pairs.size();
  r.random_pairs = set.random_pairs.size();
  r.word_repeatability = share(set.true_pairs, original_words, revisit_words);
  r.word_collision = share(set.random_pairs, original_words, revisit_words);
  for (int depth = 1; depth < L; ++depth) {
    std::vector<WordId> ow, rw;
    std::vector<NodeId> on, rn;
    QuantizeAll(vocabulary, set.originals, L - depth, &ow, &on, &pool);
    QuantizeAll(vocabulary, set.revisits, L - depth, &rw, &rn, &pool);
    r.level_repeatability.push_back(share(set.true_pairs, on, rn));
    r.level_collision.push_back(share(set.random_pairs, on, rn));
  }
  r.level_repeatability.push_back(r.word_repeatability);
  r.level_collision.push_back(r.word_collision);
  r.fv_depth = std::max(L - options.levelsup, 0);

  // Retrieval: the originals and the distractors form the database.
  std::vector<BowVector> database = BowVectors(vocabulary, set.originals, &pool);
  const std::vector<BowVector> extra = BowVectors(vocabulary, set.distractors, &pool);
  database.insert(database.end(), extra.begin(), extra.end());
  const std::vector<BowVector> queries = BowVectors(vocabulary, set.revisits, &pool);
  std::vector<std::size_t> ranks(queries.size());
  const ScoringType scoring = vocabulary.scoring();
  pool.For(queries.size(), [&](std::size_t q) {
    const double truth = Score(queries[q], database[q], scoring);
    std::size_t rank = 1;
    for (std::size_t e = 0; e < database.size(); ++e) {
      if (e != q && Score(queries[q], database[e], scoring) >= truth) ++rank;
    }
    ranks[q] = rank;
  });
  for (std::size_t rank : ranks) {
    r.recall_at_1 += rank <= 1;
    r.recall_at_5 += rank <= 5;
    r.recall_at_10 += rank <= 10;
    r.mrr += 1.0 / static_cast<double>(rank);
  }
  const double q = static_cast<double>(std::max<std::size_t>(queries.size(), 1));
  r.recall_at_1 /= q;
  r.recall_at_5 /= q;
  r.recall_at_10 /= q;
  r.mrr /= q;
  r.queries = queries.size();
  r.database = database.size();
  r.seconds = SecondsSince(start);
  return r;
}

}  // namespace hbrb
