// The trainer the server runs its jobs with.
#pragma once

#include "hbrb/server/job_manager.h"

namespace hbrb::server {

// hbrb::TrainVocabulary adapted to the job manager. `default_threads` is used
// when a job does not ask for a thread count.
TrainerFunction LibraryTrainer(int default_threads);

// The library's options for a job's options, the defaults filled in where the
// job gave none.
TrainOptions ToTrainOptions(const TrainingJobOptions& options, int default_threads);

}  // namespace hbrb::server
