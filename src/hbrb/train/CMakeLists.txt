# train: the top-down tree builder and its four clusterers, descriptor files.

# The trainer's kernels (train_kernels.inc) compiled once per SIMD level, as
# core's query kernels are; train_internal::KernelsFor picks one at run time.
# No FMA contraction, so that every level does the scalar level's float
# operations and the vocabularies are identical at every level.
add_library(hbrb_train_kernels_scalar OBJECT train_kernels_scalar.cc)
add_library(hbrb_train_kernels_avx2 OBJECT train_kernels_avx2.cc)
target_compile_options(hbrb_train_kernels_avx2 PRIVATE -mavx2 -mpopcnt -mbmi2)
add_library(hbrb_train_kernels_avx512 OBJECT train_kernels_avx512.cc)
target_compile_options(hbrb_train_kernels_avx512 PRIVATE -mavx512f -mavx512vl -mavx512bw
                       -mavx512vpopcntdq -mpopcnt -mbmi2)
foreach(_t hbrb_train_kernels_scalar hbrb_train_kernels_avx2 hbrb_train_kernels_avx512)
  target_compile_options(${_t} PRIVATE -ffp-contract=off)
  target_include_directories(${_t} PRIVATE ${HBRB_SOURCE_ROOT})
  target_link_libraries(${_t} PRIVATE hbrb_warnings)
endforeach()

hbrb_add_library(train
  SOURCES train.cc descriptor_file.cc
          $<TARGET_OBJECTS:hbrb_train_kernels_scalar> $<TARGET_OBJECTS:hbrb_train_kernels_avx2>
          $<TARGET_OBJECTS:hbrb_train_kernels_avx512>
  PUBLIC hbrb_io_lib)
