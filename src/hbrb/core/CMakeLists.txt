# core: descriptor and vector types, the vocabulary tree, transform, scoring.
# No OpenCV, no gRPC.

# Query kernels compiled for one instruction set each; chosen at run time.
add_library(hbrb_core_avx2 OBJECT kernels_avx2.cc)
target_compile_options(hbrb_core_avx2 PRIVATE -mavx2 -mpopcnt -mbmi2 -mfma)
add_library(hbrb_core_avx512 OBJECT kernels_avx512.cc)
target_compile_options(hbrb_core_avx512 PRIVATE -mavx512f -mavx512vl -mavx512bw
                       -mavx512vpopcntdq -mpopcnt -mbmi2)
foreach(_t hbrb_core_avx2 hbrb_core_avx512)
  target_include_directories(${_t} PRIVATE ${HBRB_SOURCE_ROOT})
  target_link_libraries(${_t} PRIVATE hbrb_warnings)
endforeach()

hbrb_add_library(core
  SOURCES types.cc vocabulary.cc scoring.cc dbow2_order.cc kernels_scalar.cc
          $<TARGET_OBJECTS:hbrb_core_avx2> $<TARGET_OBJECTS:hbrb_core_avx512>
  PUBLIC hbrb_util_lib)
