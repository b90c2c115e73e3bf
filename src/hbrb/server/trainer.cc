#include "hbrb/server/trainer.h"

#include <algorithm>

#include "hbrb/rpc/convert.h"
#include "hbrb/util/error.h"

namespace hbrb::server {

TrainOptions ToTrainOptions(const v1::TrainOptions& options, int default_threads) {
  TrainOptions result;
  result.k = static_cast<int>(options.k());
  result.L = static_cast<int>(options.l());
  switch (options.clusterer()) {
    case v1::CLUSTERER_UNSPECIFIED:
    case v1::CLUSTERER_HBRB:
      result.clusterer = Clusterer::kHbrb;
      break;
    case v1::CLUSTERER_KMAJORITY:
      result.clusterer = Clusterer::kKMajority;
      break;
    case v1::CLUSTERER_LOCAL_BRB:
      result.clusterer = Clusterer::kLocalBrb;
      break;
    case v1::CLUSTERER_CONSISTENT:
      result.clusterer = Clusterer::kConsistent;
      break;
    default:
      throw Error(ErrorCode::kInvalidArgument, "options.clusterer: unknown value");
  }
  if (options.max_iterations() > 0) {
    result.max_iterations = static_cast<int>(options.max_iterations());
  }
  result.seed = options.seed();
  result.threads = options.threads() > 0 ? static_cast<int>(options.threads()) : default_threads;
  result.weighting = proto::FromProto(options.weighting()).value_or(WeightingType::kTfIdf);
  result.scoring = proto::FromProto(options.scoring()).value_or(ScoringType::kL1);
  result.record_training_words = false;
  return result;
}

TrainerFunction LibraryTrainer(int default_threads) {
  return [default_threads](TrainingSet data, const v1::TrainOptions& options,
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
