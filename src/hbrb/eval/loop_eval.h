// Evaluation of loop detection and place recognition on real sequences:
// an image sequence with a loop ground-truth matrix (precision, recall, PR
// curves) and a posed sequence split into map and query frames (recall@N by
// pose distance).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"
#include "hbrb/loops/loop_detector.h"

namespace hbrb {

// Square loop matrix: entry (i, j) is true where frame i revisits frame j.
struct LoopGroundTruth {
  int size = 0;                        // Frames (rows and columns).
  std::vector<std::uint8_t> positive;  // size x size, row-major, 1 where a loop.

  bool IsLoop(std::size_t query, std::size_t match) const;
  bool HasLoop(std::size_t query) const;  // Any positive in the query's row.
  std::size_t positives() const;
  std::size_t frames_with_loops() const;  // Rows with a positive.
};

// Parses an uncompressed 8-bit palettised BMP (bottom-up or top-down rows); a
// pixel is positive when its palette colour's mean channel exceeds 127.
// Throws Error (kCorrupt, or kUnsupported for other BMP kinds) naming
// `source` and the offset or field at fault, and (kCorrupt) unless square.
LoopGroundTruth ParseLoopGroundTruthBmp(const std::uint8_t* data, std::size_t size,
                                        const std::string& source);
LoopGroundTruth ReadLoopGroundTruth(const std::string& path);

// Translations (elements 3, 7, 11) of a KITTI pose file: one 3x4 row-major
// matrix per line. Throws Error (kCorrupt) naming the file and line.
std::vector<std::array<double, 3>> ReadPoseTranslations(const std::string& path);

// ORB frames of the images, in order, on `threads` threads (0: all). Throws
// the first error met (e.g. an unreadable image).
std::vector<Frame> ExtractFrames(const std::vector<std::string>& paths, const OrbOptions& orb,
                                 int threads);

// One point of a precision/recall curve.
struct PrPoint {
  double threshold = 0;            // Score threshold giving this point.
  std::size_t predictions = 0;     // Loops reported at this threshold.
  std::size_t true_positives = 0;  // Reported loops the ground truth confirms.
  double precision = 1;            // true_positives / predictions (1 when none).
  double recall = 0;               // true_positives / frames with a loop.
};

// Highest recall among points of precision 1 with at least one prediction
// (0 if none); `threshold` receives that point's threshold when not null.
double RecallAtFullPrecision(const std::vector<PrPoint>& curve, double* threshold = nullptr);

struct SequenceEvalOptions {
  LoopDetectorOptions detector;  // Detector options of the reported operating point.
  // min_normalized_score values (min_score when normalisation is off) of the
  // detector curve; each is a full run of the sequence.
  std::vector<double> thresholds = {0,   0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8,
                                    0.9, 1.0, 1.2, 1.4, 1.7, 2.0, 2.5, 3.0};
};

struct SequenceEvalResult {
  std::size_t frames = 0;                  // Frames run through the detector.
  std::size_t frames_with_loops = 0;       // Frames the ground truth gives a revisit.
  std::size_t detections = 0;              // Verified loops at the operating point.
  std::size_t true_positives = 0;          // ... confirmed by the ground truth.
  double precision = 1;                    // At the operating point.
  double recall = 0;                       // At the operating point.
  double recall_at_full_precision = 0;     // Best recall at precision 1 along detector_curve.
  double threshold_at_full_precision = 0;  // Its threshold.
  std::vector<PrPoint> detector_curve;     // One point per SequenceEvalOptions::thresholds.
  std::vector<PrPoint> retrieval_curve;    // Raw top-1 retrieval, every distinct top score.
  double retrieval_recall_at_full_precision = 0;  // Best recall at precision 1 along it.
  std::vector<LoopResult> results;                // Per frame, at the operating point.
  std::array<std::size_t, 5> status_counts{};     // Per LoopStatus value, at the operating point.
};

// Runs the frames in order through a fresh detector per threshold (each frame
// added after its query) and scores the verified loops and the raw top-1
// retrievals against `truth` (frame i is row i).
SequenceEvalResult EvaluateLoopSequence(const VocabularyPtr& vocabulary,
                                        const std::vector<Frame>& frames,
                                        const LoopGroundTruth& truth,
                                        const SequenceEvalOptions& options);

struct PlaceRecognitionOptions {
  double radius = 5;       // A match is right within this distance (pose units, metres).
  std::size_t top = 5;     // The N of the recall@N reported beside recall@1.
  std::size_t stride = 2;  // Frames 0, stride, 2 stride, ... are the map; the next ones queries.
};

struct PlaceRecognitionResult {
  std::size_t map_frames = 0;    // Database entries.
  std::size_t queries = 0;       // Queries with at least one map frame within the radius.
  double recall_at_1 = 0;        // Queries whose best match is within the radius.
  double recall_at_n = 0;        // Queries with a match within the radius among the best top.
  double mean_top_distance = 0;  // Mean distance from a query to its best match.
};

// Map frames are those whose index is a multiple of `stride` (the even frames
// by default), the queries frames at index % stride == 1; `positions[i]` is
// frame i's position.
PlaceRecognitionResult EvaluatePlaceRecognition(const Vocabulary& vocabulary,
                                                const std::vector<Frame>& frames,
                                                const std::vector<std::array<double, 3>>& positions,
                                                const PlaceRecognitionOptions& options);

// A named curve for WritePrCurvePng.
struct NamedCurve {
  std::string name;             // Legend text.
  std::vector<PrPoint> points;  // Any order; drawn by increasing recall.
  int color = -1;               // Palette index (10 colours, cycled); -1: the curve's position.
  bool thin = false;            // Thin line and hollow markers (e.g. a baseline).
  // The point the detector runs at, drawn as a large diamond outlined in
  // black (explained in the legend), when set.
  std::optional<PrPoint> operating_point = std::nullopt;
};

// The colour (blue, green, red) of palette index `color` of WritePrCurvePng.
std::array<std::uint8_t, 3> PrCurveColor(int color);

// Where WritePrCurvePng draws: the frame of the plot area in pixels of its
// 800 x 600 image, and the precision range it spans. Precision runs from
// `precision_floor` (the lowest tenth at or below every point) at the bottom
// to a little above 1 at the top, so that a curve at precision 1 is drawn
// inside the frame.
struct PrPlotLayout {
  int width = 800;             // Image width, pixels.
  int height = 600;            // Image height, pixels.
  int frame_left = 90;         // Column of the frame's left side (recall 0).
  int frame_right = 770;       // Column of the frame's right side (recall 1).
  int frame_top = 60;          // Row of the frame's top side (precision_top).
  int frame_bottom = 520;      // Row of the frame's bottom side (precision_floor).
  double precision_floor = 0;  // Precision at frame_bottom.
  double precision_top = 1;    // Precision at frame_top (above 1).

  // The pixel (column, row) of a point.
  std::array<int, 2> Pixel(double recall, double precision) const;
};

// The layout WritePrCurvePng uses for `curves`.
PrPlotLayout PrCurveLayout(const std::vector<NamedCurve>& curves);

// Draws precision against recall (both 0..1) with axes, ticks, legend and
// title into a PNG. Throws Error (kIo) when the file cannot be written.
void WritePrCurvePng(const std::string& path, const std::string& title,
                     const std::vector<NamedCurve>& curves);

}  // namespace hbrb
