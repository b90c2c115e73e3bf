// The trainer's kernels compiled for AVX2 (-mavx2 -mpopcnt -mbmi2, see
// CMakeLists.txt).
#include "hbrb/train/train_kernels.inc"

namespace hbrb::train_internal {

const TrainKernels& Avx2TrainKernels() { return kLevelKernels; }

}  // namespace hbrb::train_internal
