#include "hbrb/server/trainer.h"

#include <algorithm>

namespace hbrb::server {

TrainOptions ToTrainOptions(const TrainingJobOptions& options, int default_threads) {
  TrainOptions result;
  result.k = options.k;
  result.L = options.L;
  result.clusterer = options.clusterer.value_or(Clusterer::kHbrb);
  if (options.max_iterations > 0) result.max_iterations = options.max_iterations;
  result.seed = options.seed;
  result.threads = options.threads > 0 ? options.threads : default_threads;
  result.weighting = options.weighting.value_or(WeightingType::kTfIdf);
  result.scoring = options.scoring.value_or(ScoringType::kL1);
  result.record_training_words = false;
  return result;
}

TrainerFunction LibraryTrainer(int default_threads) {
  return [default_threads](TrainingSet data, const TrainingJobOptions& options,
                           const JobProgress& progress, const JobCancelled& cancelled) {
    const TrainOptions train_options = ToTrainOptions(options, default_threads);
    TrainCallbacks callbacks;
    callbacks.on_progress = [&progress](const TrainProgress& report) {
      double fraction = 0.95;
      if (report.stage != "weighting" && report.descriptors_total > 0) {
        fraction = 0.95 * static_cast<double>(report.descriptors_processed) /
                   static_cast<double>(report.descriptors_total);
      }
      progress(
          std::min(fraction, 0.99),
          report.stage + (report.stage == "clustering" ? " level " + std::to_string(report.level)
                                                       : std::string()));
    };
    callbacks.keep_going = [&cancelled] { return !cancelled(); };
    TrainResult result = TrainVocabulary(std::move(data), train_options, callbacks);
    return result.vocabulary;
  };
}

}  // namespace hbrb::server
