# libFuzzer targets, one per vocabulary reader (see README.md). Built only with
# -DHBRB_FUZZ=ON and clang.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "HBRB_FUZZ=ON needs clang: CC=clang CXX=clang++ cmake ...")
endif()

set(_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
    -fno-omit-frame-pointer)
# Coverage feedback from the library itself, not only from the targets.
foreach(_lib hbrb_util_lib hbrb_core_lib hbrb_io_lib hbrb_train_lib hbrb_features_lib hbrb_place_lib hbrb_loops_lib)
  target_compile_options(${_lib} PRIVATE -fsanitize=fuzzer-no-link)
endforeach()

foreach(_reader orbslam_text orbslam_binary yaml fbow dbow3 any database)
  set(_target hbrb_fuzz_${_reader})
  add_executable(${_target} fuzz_${_reader}.cc)
  target_compile_options(${_target} PRIVATE ${_fuzz_flags})
  target_link_options(${_target} PRIVATE ${_fuzz_flags})
  target_link_libraries(${_target} PRIVATE hbrb_loops_lib hbrb_warnings)
endforeach()
