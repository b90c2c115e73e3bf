// The trainer the server runs its jobs with.
#pragma once

#include "hbrb_server/job_manager.h"

namespace hbrb::server {

// The library's trainer adapted to the job manager; empty when this build has
// none (training calls then fail with UNIMPLEMENTED).
TrainerFunction LibraryTrainer();

}  // namespace hbrb::server
