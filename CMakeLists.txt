cmake_minimum_required(VERSION 3.25)
project(hbrb VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HBRB_WERROR "Treat warnings in hbrb's own code as errors" ON)
option(HBRB_BUILD_TESTS "Build the test suite" ON)
option(HBRB_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)
option(HBRB_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
set(HBRB_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")
set(HBRB_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
    "Shared test and evaluation data (tests skip where it is absent)")

find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
if(HBRB_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(HBRB_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# The fuzz build instruments the whole library with ASan and UBSan (the
# fuzz targets would miss memory errors in uninstrumented library code).
if(HBRB_FUZZ AND NOT HBRB_SANITIZE)
  set(HBRB_SANITIZE address,undefined)
endif()

if(HBRB_SANITIZE)
  string(REPLACE "," ";" _san_list "${HBRB_SANITIZE}")
  foreach(_san IN LISTS _san_list)
    add_compile_options(-fsanitize=${_san})
    add_link_options(-fsanitize=${_san})
  endforeach()
  add_compile_options(-fno-omit-frame-pointer -fno-sanitize-recover=all)
endif()

# Warnings for hbrb's own targets only (generated and third-party code excluded).
add_library(hbrb_warnings INTERFACE)
target_compile_options(hbrb_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       $<$<BOOL:${HBRB_WERROR}>:-Werror>)

add_subdirectory(src)

if(HBRB_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
# With HBRB_BUILD_TESTS=OFF the fuzz targets are still defined (tests/ adds
# them itself otherwise): -DHBRB_FUZZ=ON needs only the libraries.
if(HBRB_FUZZ AND NOT HBRB_BUILD_TESTS)
  add_subdirectory(tests/fuzz ${CMAKE_BINARY_DIR}/tests/fuzz)
endif()
