# A project outside hbrb that uses the installed package, as a SLAM system
# would: configured with -DCMAKE_PREFIX_PATH=<prefix> and a C++ standard of 11
# or 14 (HBRB_CONSUMER_STANDARD).
cmake_minimum_required(VERSION 3.16)
project(hbrb_consumer LANGUAGES CXX)

set(HBRB_CONSUMER_STANDARD 11 CACHE STRING "C++ standard of the consumer")
set(CMAKE_CXX_STANDARD ${HBRB_CONSUMER_STANDARD})
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

find_package(hbrb CONFIG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core)

add_executable(hbrb_consumer consumer.cc)
target_compile_options(hbrb_consumer PRIVATE -Wall -Wextra -Wpedantic -Werror)
target_link_libraries(hbrb_consumer PRIVATE hbrb::client opencv_core)

# The vocabulary alone: hbrb::io (on hbrb::core), C++20 like its headers.
add_executable(hbrb_core_consumer core_consumer.cc)
set_target_properties(hbrb_core_consumer PROPERTIES CXX_STANDARD 20)
target_link_libraries(hbrb_core_consumer PRIVATE hbrb::io)
