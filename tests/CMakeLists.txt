# Test suite. Every test reads shared data from HBRB_DATA_DIR (overridable at
# run time by the environment variable of the same name) and skips with a
# message where it is absent.
include(GoogleTest)

# Tests of a module live in tests/<module>/; helpers shared by several
# folders in support/.
add_library(hbrb_test_support STATIC support/test_support.cc)
target_include_directories(hbrb_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_link_libraries(hbrb_test_support PUBLIC hbrb_core_lib GTest::gtest PRIVATE hbrb_warnings)

# Real loop-detection fixtures (frames from the shared images), for the loops,
# eval and server tests.
add_library(hbrb_loops_test_support STATIC support/loops_test_util.cc)
target_link_libraries(hbrb_loops_test_support PUBLIC hbrb_test_support hbrb_eval_lib
                      PRIVATE hbrb_warnings)
target_compile_definitions(hbrb_test_support PRIVATE
  HBRB_DEFAULT_DATA_DIR="${HBRB_DATA_DIR}"
  HBRB_BINARY_DIR="${CMAKE_BINARY_DIR}"
  HBRB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# hbrb_add_gtest(NAME SOURCES ... [LIBS ...]): one gtest executable, each test
# registered with ctest.
function(hbrb_add_gtest name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE hbrb_test_support GTest::gtest_main hbrb_warnings ${ARG_LIBS})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "HBRB_DATA_DIR=${HBRB_DATA_DIR}")
endfunction()

foreach(_dir util core io train features place keyframes loops eval tools server client fleet
        deploy)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${_dir}/CMakeLists.txt")
    add_subdirectory(${_dir})
  endif()
endforeach()
if(HBRB_BUILD_BENCHMARKS AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt")
  add_subdirectory(bench)
endif()
if(HBRB_FUZZ AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/fuzz/CMakeLists.txt")
  add_subdirectory(fuzz)
endif()

# core and io stand alone: the link check program (src/link_check) loads a
# vocabulary with nothing but them, and links no OpenCV, gRPC or protobuf.
add_test(NAME core_io_link_check
  COMMAND hbrb_core_io_link_check ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/seeds/orbslam_text/tiny.txt)
set_tests_properties(core_io_link_check PROPERTIES PASS_REGULAR_EXPRESSION "orbslam-txt words")
add_test(NAME core_io_link_check_no_heavy_dependencies
  COMMAND sh -c "! ldd \"$0\" | grep -E 'opencv|grpc|protobuf|spdlog'"
          $<TARGET_FILE:hbrb_core_io_link_check>)
