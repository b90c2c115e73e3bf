// The trainer's kernels compiled for AVX-512 (-mavx512f -mavx512vl -mavx512bw
// -mavx512vpopcntdq -mpopcnt -mbmi2, see CMakeLists.txt).
#include "hbrb/train/train_kernels.inc"

namespace hbrb::train_internal {

const TrainKernels& Avx512TrainKernels() { return kLevelKernels; }

}  // namespace hbrb::train_internal
