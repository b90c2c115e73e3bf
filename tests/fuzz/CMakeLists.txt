# libFuzzer targets (see README.md). Built only with -DHBRB_FUZZ=ON and clang.
# Added by tests/CMakeLists.txt, or by the top-level CMakeLists.txt when
# HBRB_BUILD_TESTS is OFF: the targets need only the libraries. HBRB_FUZZ also
# builds the whole library with ASan and UBSan (top-level CMakeLists.txt,
# HBRB_SANITIZE defaults to address,undefined).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "HBRB_FUZZ=ON needs clang: CC=clang CXX=clang++ cmake ...")
endif()

set(_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
    -fno-omit-frame-pointer)
# Coverage feedback from the library itself, not only from the targets.
foreach(_lib hbrb_util_lib hbrb_core_lib hbrb_io_lib hbrb_train_lib hbrb_features_lib
             hbrb_place_lib hbrb_loops_lib hbrb_rpc_lib)
  target_compile_options(${_lib} PRIVATE -fsanitize=fuzzer-no-link)
endforeach()

# hbrb_add_fuzz(NAME LIBS...): hbrb_fuzz_NAME from fuzz_NAME.cc.
set(HBRB_FUZZ_TARGETS "")
function(hbrb_add_fuzz name)
  set(_target hbrb_fuzz_${name})
  add_executable(${_target} fuzz_${name}.cc)
  target_compile_options(${_target} PRIVATE ${_fuzz_flags})
  target_link_options(${_target} PRIVATE ${_fuzz_flags})
  target_link_libraries(${_target} PRIVATE ${ARGN} hbrb_warnings)
  set(HBRB_FUZZ_TARGETS ${HBRB_FUZZ_TARGETS} ${_target} PARENT_SCOPE)
endfunction()

foreach(_reader orbslam_text orbslam_binary yaml fbow dbow3 any database)
  hbrb_add_fuzz(${_reader} hbrb_loops_lib)
endforeach()
hbrb_add_fuzz(recovery hbrb_place_lib ZLIB::ZLIB)
hbrb_add_fuzz(rpc_convert hbrb_rpc_lib)

# `cmake --build build-fuzz --target hbrb_fuzz` builds every fuzz target and
# nothing else.
add_custom_target(hbrb_fuzz DEPENDS ${HBRB_FUZZ_TARGETS})
