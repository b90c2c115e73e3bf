// The trainer's kernels in portable C++ (the reference of every other level),
// and the run-time choice of a level.
#include "hbrb/train/train_kernels.inc"
#include "hbrb/util/simd.h"

namespace hbrb::train_internal {

const TrainKernels& ScalarTrainKernels() { return kLevelKernels; }

const TrainKernels& KernelsFor(SimdLevel level) {
  switch (ResolveSimdLevel(level)) {
    case SimdLevel::kAvx512:
      return Avx512TrainKernels();
    case SimdLevel::kAvx2:
      return Avx2TrainKernels();
    default:
      return ScalarTrainKernels();
  }
}

}  // namespace hbrb::train_internal
