#include "hbrb/eval/loop_eval.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <exception>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <thread>

#include "hbrb/io/io.h"
#include "hbrb/place/place_store.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"
#include "hbrb/util/thread_pool.h"

namespace hbrb {
namespace {

double Distance(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  const double dx = a[0] - b[0];
  const double dy = a[1] - b[1];
  const double dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

PrPoint MakePoint(double threshold, std::size_t predictions, std::size_t true_positives,
                  std::size_t frames_with_loops) {
  PrPoint point;
  point.threshold = threshold;
  point.predictions = predictions;
  point.true_positives = true_positives;
  point.precision = predictions == 0
                        ? 1.0
                        : static_cast<double>(true_positives) / static_cast<double>(predictions);
  point.recall = frames_with_loops == 0
                     ? 0.0
                     : static_cast<double>(true_positives) / static_cast<double>(frames_with_loops);
  return point;
}

std::vector<LoopResult> RunSequence(const VocabularyPtr& vocabulary,
                                    const std::vector<Frame>& frames,
                                    const LoopDetectorOptions& options) {
  LoopDetector detector(vocabulary, options);
  std::vector<LoopResult> results;
  results.reserve(frames.size());
  for (const Frame& frame : frames) results.push_back(detector.Detect(frame, true));
  return results;
}

void CountDetections(const std::vector<LoopResult>& results, const LoopGroundTruth& truth,
                     std::size_t* detections, std::size_t* true_positives) {
  *detections = 0;
  *true_positives = 0;
  for (std::size_t i = 0; i < results.size(); ++i) {
    if (!results[i].detected()) continue;
    ++*detections;
    if (truth.IsLoop(i, results[i].match)) ++*true_positives;
  }
}

}  // namespace

bool LoopGroundTruth::IsLoop(std::size_t query, std::size_t match) const {
  const std::size_t n = static_cast<std::size_t>(size);
  return query < n && match < n && positive[query * n + match] != 0;
}

bool LoopGroundTruth::HasLoop(std::size_t query) const {
  const std::size_t n = static_cast<std::size_t>(size);
  if (query >= n) return false;
  const auto row = positive.begin() + static_cast<std::ptrdiff_t>(query * n);
  return std::any_of(row, row + static_cast<std::ptrdiff_t>(n), [](std::uint8_t v) { return v; });
}

std::size_t LoopGroundTruth::positives() const {
  return static_cast<std::size_t>(std::count(positive.begin(), positive.end(), 1));
}

std::size_t LoopGroundTruth::frames_with_loops() const {
  std::size_t count = 0;
  for (std::size_t i = 0; i < static_cast<std::size_t>(size); ++i) count += HasLoop(i) ? 1 : 0;
  return count;
}

LoopGroundTruth ParseLoopGroundTruthBmp(const std::uint8_t* data, std::size_t size,
                                        const std::string& source) {
  if (size < 54) ThrowCorruptAt(source, 0, "file of " + std::to_string(size) + " bytes is no BMP");
  if (data[0] != 'B' || data[1] != 'M') ThrowCorruptAt(source, 0, "no 'BM' signature");
  const std::uint32_t pixel_offset = LoadLittleEndian<std::uint32_t>(data + 10);
  const std::uint32_t header_size = LoadLittleEndian<std::uint32_t>(data + 14);
  if (header_size < 40) {
    throw Error(ErrorCode::kUnsupported, source + ": offset 14: BMP header of " +
                                             std::to_string(header_size) +
                                             " bytes (only BITMAPINFOHEADER and later)");
  }
  const std::int32_t width = LoadLittleEndian<std::int32_t>(data + 18);
  const std::int32_t height = LoadLittleEndian<std::int32_t>(data + 22);
  const std::uint16_t bits = LoadLittleEndian<std::uint16_t>(data + 28);
  const std::uint32_t compression = LoadLittleEndian<std::uint32_t>(data + 30);
  std::uint32_t colors = LoadLittleEndian<std::uint32_t>(data + 46);
  if (bits != 8) {
    throw Error(ErrorCode::kUnsupported,
                source + ": offset 28: " + std::to_string(bits) + " bits per pixel (need 8)");
  }
  if (compression != 0) {
    throw Error(ErrorCode::kUnsupported, source + ": offset 30: compression " +
                                             std::to_string(compression) + " (need none)");
  }
  if (width <= 0 || height == 0 || height == std::numeric_limits<std::int32_t>::min()) {
    ThrowCorruptAt(source, 18,
                   "image of " + std::to_string(width) + " x " + std::to_string(height));
  }
  const std::size_t rows = static_cast<std::size_t>(height < 0 ? -height : height);
  const std::size_t columns = static_cast<std::size_t>(width);
  if (rows != columns) {
    ThrowCorruptAt(source, 18,
                   "loop matrix must be square, not " + std::to_string(columns) + " x " +
                       std::to_string(rows));
  }
  if (colors == 0) colors = 256;
  if (colors > 256) ThrowCorruptAt(source, 46, std::to_string(colors) + " palette colours");
  const std::size_t palette_offset = 14 + static_cast<std::size_t>(header_size);
  if (palette_offset + 4 * static_cast<std::size_t>(colors) > size) {
    ThrowCorruptAt(source, palette_offset, "palette runs past the end of the file");
  }
  std::vector<bool> white(colors);
  for (std::uint32_t c = 0; c < colors; ++c) {
    const std::uint8_t* bgr = data + palette_offset + 4 * c;
    white[c] = (bgr[0] + bgr[1] + bgr[2]) > 3 * 127;
  }
  const std::size_t stride = (columns + 3) / 4 * 4;
  if (pixel_offset < palette_offset || pixel_offset + stride * rows > size) {
    ThrowCorruptAt(source, 10,
                   "pixel data at " + std::to_string(pixel_offset) + " (" +
                       std::to_string(stride * rows) + " bytes) outside the file of " +
                       std::to_string(size) + " bytes");
  }
  LoopGroundTruth truth;
  truth.size = static_cast<int>(rows);
  truth.positive.assign(rows * columns, 0);
  for (std::size_t r = 0; r < rows; ++r) {
    const std::size_t stored_row = height > 0 ? rows - 1 - r : r;
    const std::uint8_t* line = data + pixel_offset + stored_row * stride;
    for (std::size_t c = 0; c < columns; ++c) {
      if (line[c] >= colors) {
        ThrowCorruptAt(source, static_cast<std::size_t>(line - data) + c,
                       "palette index " + std::to_string(line[c]) + " beyond " +
                           std::to_string(colors) + " colours");
      }
      truth.positive[r * columns + c] = white[line[c]] ? 1 : 0;
    }
  }
  return truth;
}

LoopGroundTruth ReadLoopGroundTruth(const std::string& path) {
  const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
  return ParseLoopGroundTruthBmp(bytes.data(), bytes.size(), path);
}

std::vector<std::array<double, 3>> ReadPoseTranslations(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::kNotFound, path + ": cannot open pose file");
  std::vector<std::array<double, 3>> positions;
  std::string line;
  std::size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream fields(line);
    std::array<double, 12> pose{};
    for (double& value : pose) {
      if (!(fields >> value)) {
        throw Error(ErrorCode::kCorrupt,
                    path + ": line " + std::to_string(number) + ": expected 12 numbers");
      }
    }
    std::string extra;
    if (fields >> extra) {
      throw Error(ErrorCode::kCorrupt,
                  path + ": line " + std::to_string(number) + ": more than 12 fields");
    }
    positions.push_back({pose[3], pose[7], pose[11]});
  }
  return positions;
}

std::vector<Frame> ExtractFrames(const std::vector<std::string>& paths, const OrbOptions& orb,
                                 int threads) {
  std::vector<Frame> frames(paths.size());
  ThreadPool pool(threads);
  pool.For(paths.size(), [&](std::size_t i) {
    ImageFeatures features = ExtractOrbFromFile(paths[i], orb);
    frames[i].descriptors = std::move(features.descriptors);
    frames[i].keypoints = std::move(features.keypoints);
  });
  return frames;
}

double RecallAtFullPrecision(const std::vector<PrPoint>& curve, double* threshold) {
  double best = 0;
  bool found = false;
  for (const PrPoint& point : curve) {
    if (point.predictions == 0 || point.true_positives != point.predictions) continue;
    if (!found || point.recall > best) {
      best = point.recall;
      found = true;
      if (threshold) *threshold = point.threshold;
    }
  }
  return best;
}

SequenceEvalResult EvaluateLoopSequence(const VocabularyPtr& vocabulary,
                                        const std::vector<Frame>& frames,
                                        const LoopGroundTruth& truth,
                                        const SequenceEvalOptions& options) {
  if (frames.size() > static_cast<std::size_t>(truth.size)) {
    throw Error(ErrorCode::kInvalidArgument,
                "EvaluateLoopSequence: " + std::to_string(frames.size()) +
                    " frames for a ground truth of " + std::to_string(truth.size));
  }
  SequenceEvalResult result;
  result.frames = frames.size();
  for (std::size_t i = 0; i < frames.size(); ++i) result.frames_with_loops += truth.HasLoop(i);

  result.results = RunSequence(vocabulary, frames, options.detector);
  CountDetections(result.results, truth, &result.detections, &result.true_positives);
  const PrPoint operating =
      MakePoint(0, result.detections, result.true_positives, result.frames_with_loops);
  result.precision = operating.precision;
  result.recall = operating.recall;
  for (const LoopResult& r : result.results) ++result.status_counts[static_cast<int>(r.status)];

  for (double threshold : options.thresholds) {
    LoopDetectorOptions swept = options.detector;
    if (swept.normalize_scores) {
      swept.min_normalized_score = threshold;
    } else {
      swept.min_score = threshold;
    }
    std::size_t detections = 0;
    std::size_t true_positives = 0;
    CountDetections(RunSequence(vocabulary, frames, swept), truth, &detections, &true_positives);
    result.detector_curve.push_back(
        MakePoint(threshold, detections, true_positives, result.frames_with_loops));
  }
  result.recall_at_full_precision =
      RecallAtFullPrecision(result.detector_curve, &result.threshold_at_full_precision);

  std::vector<std::pair<double, bool>> retrievals;  // (top score, right)
  for (std::size_t i = 0; i < result.results.size(); ++i) {
    const LoopResult& r = result.results[i];
    if (r.top_entry) retrievals.emplace_back(r.top_score, truth.IsLoop(i, *r.top_entry));
  }
  std::sort(retrievals.begin(), retrievals.end(),
            [](const auto& a, const auto& b) { return a.first > b.first; });
  std::size_t true_positives = 0;
  for (std::size_t i = 0; i < retrievals.size(); ++i) {
    true_positives += retrievals[i].second ? 1 : 0;
    if (i + 1 < retrievals.size() && retrievals[i + 1].first == retrievals[i].first) continue;
    result.retrieval_curve.push_back(
        MakePoint(retrievals[i].first, i + 1, true_positives, result.frames_with_loops));
  }
  result.retrieval_recall_at_full_precision = RecallAtFullPrecision(result.retrieval_curve);
  return result;
}

PlaceRecognitionResult EvaluatePlaceRecognition(const Vocabulary& vocabulary,
                                                const std::vector<Frame>& frames,
                                                const std::vector<std::array<double, 3>>& positions,
                                                const PlaceRecognitionOptions& options) {
  if (options.stride < 2) {
    throw Error(ErrorCode::kInvalidArgument, "PlaceRecognitionOptions.stride must be >= 2");
  }
  if (positions.size() < frames.size()) {
    throw Error(ErrorCode::kInvalidArgument,
                "EvaluatePlaceRecognition: " + std::to_string(positions.size()) + " poses for " +
                    std::to_string(frames.size()) + " frames");
  }
  PlaceStore database(vocabulary.checksum(), vocabulary.scoring());
  std::vector<std::size_t> map_frame;  // Entry id -> frame index.
  for (std::size_t i = 0; i < frames.size(); i += options.stride) {
    BowVector bow;
    vocabulary.Transform(frames[i].descriptors.data(),
                         frames[i].descriptors.size() / kDescriptorBytes, &bow);
    database.Add(std::move(bow));
    map_frame.push_back(i);
  }
  PlaceRecognitionResult result;
  result.map_frames = map_frame.size();
  std::size_t right_at_1 = 0;
  std::size_t right_at_n = 0;
  double distance_sum = 0;
  DatabaseQueryOptions query_options;
  query_options.max_results = std::max<std::size_t>(1, options.top);
  for (std::size_t q = 1; q < frames.size(); q += options.stride) {
    const bool reachable = std::any_of(map_frame.begin(), map_frame.end(), [&](std::size_t m) {
      return Distance(positions[q], positions[m]) <= options.radius;
    });
    if (!reachable) continue;
    ++result.queries;
    BowVector bow;
    vocabulary.Transform(frames[q].descriptors.data(),
                         frames[q].descriptors.size() / kDescriptorBytes, &bow);
    const std::vector<DatabaseQueryResult> found = database.Query(bow, query_options);
    if (found.empty()) continue;
    const double top_distance = Distance(positions[q], positions[map_frame[found[0].entry]]);
    distance_sum += top_distance;
    if (top_distance <= options.radius) ++right_at_1;
    for (const DatabaseQueryResult& r : found) {
      if (Distance(positions[q], positions[map_frame[r.entry]]) <= options.radius) {
        ++right_at_n;
        break;
      }
    }
  }
  if (result.queries > 0) {
    const double queries = static_cast<double>(result.queries);
    result.recall_at_1 = static_cast<double>(right_at_1) / queries;
    result.recall_at_n = static_cast<double>(right_at_n) / queries;
    result.mean_top_distance = distance_sum / queries;
  }
  return result;
}

namespace {

// A dashed line: 8 pixels drawn, 5 left out.
void DrawDashedLine(cv::Mat& image, cv::Point from, cv::Point to, const cv::Scalar& color,
                    int thickness) {
  const double length = std::hypot(to.x - from.x, to.y - from.y);
  if (length < 1) return;
  for (double start = 0; start < length; start += 13) {
    const double end = std::min(length, start + 8);
    const cv::Point a = from + (to - from) * (start / length);
    const cv::Point b = from + (to - from) * (end / length);
    cv::line(image, a, b, color, thickness, cv::LINE_AA);
  }
}

void DrawMarker(cv::Mat& image, cv::Point p, const cv::Scalar& color, bool hollow) {
  if (hollow) {
    cv::rectangle(image, p - cv::Point(3, 3), p + cv::Point(3, 3), color, 1, cv::LINE_AA);
  } else {
    cv::circle(image, p, 4, color, cv::FILLED, cv::LINE_AA);
  }
}

// The operating point: a diamond of radius 9 filled with the curve's colour,
// outlined in black.
void DrawOperatingPoint(cv::Mat& image, cv::Point p, const cv::Scalar& fill) {
  const std::vector<cv::Point> diamond = {p + cv::Point(0, -9), p + cv::Point(9, 0),
                                          p + cv::Point(0, 9), p + cv::Point(-9, 0)};
  cv::fillConvexPoly(image, diamond, fill, cv::LINE_8);
  cv::polylines(image, diamond, true, cv::Scalar(0, 0, 0), 1, cv::LINE_8);
}

const std::vector<cv::Scalar>& Palette() {
  // BGR; no grey, which antialiased black text would be taken for.
  static const std::vector<cv::Scalar> colors = {
      {200, 60, 20},  {20, 20, 210}, {30, 150, 30}, {160, 30, 160},  {0, 140, 230},
      {20, 160, 200}, {180, 170, 0}, {60, 60, 140}, {140, 100, 255}, {0, 90, 40}};
  return colors;
}

cv::Scalar CurveColor(const NamedCurve& curve, std::size_t position) {
  const std::size_t index = curve.color >= 0 ? static_cast<std::size_t>(curve.color) : position;
  return Palette()[index % Palette().size()];
}

}  // namespace

std::array<std::uint8_t, 3> PrCurveColor(int color) {
  const cv::Scalar& c = Palette()[static_cast<std::size_t>(std::max(color, 0)) % Palette().size()];
  return {static_cast<std::uint8_t>(c[0]), static_cast<std::uint8_t>(c[1]),
          static_cast<std::uint8_t>(c[2])};
}

std::array<int, 2> PrPlotLayout::Pixel(double recall, double precision) const {
  const double y = (precision_top - precision) / (precision_top - precision_floor);
  return {frame_left + static_cast<int>(std::lround(recall * (frame_right - frame_left))),
          frame_top + static_cast<int>(std::lround(y * (frame_bottom - frame_top)))};
}

PrPlotLayout PrCurveLayout(const std::vector<NamedCurve>& curves) {
  PrPlotLayout layout;
  // Precision from the lowest point's tenth up to 1: detectors mostly sit
  // near precision 1, where a 0..1 axis would pile their curves together.
  double lowest = 1;
  for (const NamedCurve& curve : curves) {
    for (const PrPoint& point : curve.points) lowest = std::min(lowest, point.precision);
    if (curve.operating_point) lowest = std::min(lowest, curve.operating_point->precision);
  }
  const int first_tick = std::clamp(static_cast<int>(std::floor(lowest * 10 - 1e-9)), 0, 9);
  layout.precision_floor = first_tick / 10.0;
  // Headroom of 4% of the axis (at least 18 pixels) above precision 1.
  layout.precision_top = 1 + 0.04 * (1 - layout.precision_floor);
  return layout;
}

void WritePrCurvePng(const std::string& path, const std::string& title,
                     const std::vector<NamedCurve>& curves) {
  const PrPlotLayout layout = PrCurveLayout(curves);
  const int width = layout.width;
  const int height = layout.height;
  const int left = layout.frame_left;
  const int top = layout.frame_top;
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_width = layout.frame_right - layout.frame_left;
  const int plot_height = layout.frame_bottom - layout.frame_top;
  const double precision_floor = layout.precision_floor;
  const int first_tick = static_cast<int>(std::lround(precision_floor * 10));
  auto to_pixel = [&](double recall, double precision) {
    const std::array<int, 2> p = layout.Pixel(recall, precision);
    return cv::Point(p[0], p[1]);
  };
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0);
  const cv::Scalar grid(220, 220, 220);
  for (int tick = 0; tick <= 10; ++tick) {
    const double v = tick / 10.0;
    cv::line(image, to_pixel(v, precision_floor), to_pixel(v, layout.precision_top), grid, 1);
    if (tick % 2 == 0) {
      char label[8];
      std::snprintf(label, sizeof(label), "%.1f", v);
      cv::putText(image, label, to_pixel(v, precision_floor) + cv::Point(-14, 24), font, 0.5, black,
                  1, cv::LINE_AA);
    }
  }
  // Precision ticks in hundredths, finer on a short axis.
  const int span = 100 - 10 * first_tick;
  const int step = span >= 50 ? 10 : span >= 20 ? 5 : 2;
  for (int hundredths = 10 * first_tick; hundredths <= 100; hundredths += step) {
    const double v = hundredths / 100.0;
    cv::line(image, to_pixel(0, v), to_pixel(1, v), grid, 1);
    if (span >= 50 && (hundredths - 10 * first_tick) % 20 != 0) continue;
    char label[8];
    std::snprintf(label, sizeof(label), step >= 10 ? "%.1f" : "%.2f", v);
    cv::putText(image, label, to_pixel(0, v) + cv::Point(step >= 10 ? -40 : -48, 5), font, 0.5,
                black, 1, cv::LINE_AA);
  }
  cv::rectangle(image, to_pixel(0, layout.precision_top), to_pixel(1, precision_floor), black, 1);
  cv::putText(image, "recall", cv::Point(left + plot_width / 2 - 30, height - 25), font, 0.7, black,
              1, cv::LINE_AA);
  cv::Mat label(30, 120, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(label, "precision", cv::Point(5, 22), font, 0.7, black, 1, cv::LINE_AA);
  cv::Mat rotated;
  cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  rotated.copyTo(image(cv::Rect(8, top + plot_height / 2 - 60, rotated.cols, rotated.rows)));
  cv::putText(image, title, cv::Point(left, 35), font, 0.7, black, 2, cv::LINE_AA);

  bool any_operating_point = false;
  for (const NamedCurve& curve : curves) any_operating_point |= curve.operating_point.has_value();
  const int legend_rows = static_cast<int>(curves.size()) + (any_operating_point ? 1 : 0);
  // Drawn last to first so that the first curve stays on top.
  for (std::size_t c = curves.size(); c-- > 0;) {
    const cv::Scalar color = CurveColor(curves[c], c);
    const int thickness = curves[c].thin ? 1 : 2;
    std::vector<PrPoint> points = curves[c].points;
    std::stable_sort(points.begin(), points.end(), [](const PrPoint& a, const PrPoint& b) {
      if (a.recall != b.recall) return a.recall < b.recall;
      return a.precision > b.precision;
    });
    for (std::size_t i = 0; i < points.size(); ++i) {
      const cv::Point p = to_pixel(points[i].recall, points[i].precision);
      if (i > 0) {
        const cv::Point previous = to_pixel(points[i - 1].recall, points[i - 1].precision);
        if (curves[c].thin) {
          DrawDashedLine(image, previous, p, color, thickness);
        } else {
          cv::line(image, previous, p, color, thickness, cv::LINE_AA);
        }
      }
      DrawMarker(image, p, color, curves[c].thin);
    }
  }
  // Operating points over every curve.
  for (std::size_t c = curves.size(); c-- > 0;) {
    if (!curves[c].operating_point) continue;
    const PrPoint& point = *curves[c].operating_point;
    DrawOperatingPoint(image, to_pixel(point.recall, point.precision), CurveColor(curves[c], c));
  }
  // The legend, bottom left, on a white box so that no curve runs through it.
  if (legend_rows > 0) {
    const cv::Point corner(left + 14, top + plot_height - 20 * legend_rows - 12);
    cv::rectangle(image, corner, cv::Point(left + 360, top + plot_height - 8),
                  cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(image, corner, cv::Point(left + 360, top + plot_height - 8), grid, 1);
  }
  for (std::size_t c = 0; c < curves.size(); ++c) {
    const cv::Scalar color = CurveColor(curves[c], c);
    const int thickness = curves[c].thin ? 1 : 2;
    const int row = static_cast<int>(c);
    const cv::Point legend(left + 20, top + plot_height - 20 * (legend_rows - row));
    if (curves[c].thin) {
      DrawDashedLine(image, legend, legend + cv::Point(30, 0), color, thickness);
    } else {
      cv::line(image, legend, legend + cv::Point(30, 0), color, thickness + 1, cv::LINE_AA);
    }
    DrawMarker(image, legend + cv::Point(15, 0), color, curves[c].thin);
    cv::putText(image, curves[c].name, legend + cv::Point(38, 5), font, 0.45, black, 1,
                cv::LINE_AA);
  }
  if (any_operating_point) {
    const cv::Point legend(left + 20, top + plot_height - 20);
    DrawOperatingPoint(image, legend + cv::Point(15, 0), cv::Scalar(255, 255, 255));
    cv::putText(image, "operating point (the detector's settings)", legend + cv::Point(38, 5), font,
                0.45, black, 1, cv::LINE_AA);
  }
  bool written = false;
  try {
    written = cv::imwrite(path, image);
  } catch (const cv::Exception& e) {
    throw Error(ErrorCode::kIo, path + ": cannot write PNG: " + e.what());
  }
  if (!written) throw Error(ErrorCode::kIo, path + ": cannot write PNG");
}

}  // namespace hbrb
