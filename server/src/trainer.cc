#include "hbrb_server/trainer.h"

namespace hbrb::server {

TrainerFunction LibraryTrainer() { return {}; }

}  // namespace hbrb::server
