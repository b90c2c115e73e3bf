# hbrb's modules, one library each, in dependency order (an arrow only points to
# a module listed above it):
#
#   util -> core -> io -> train -> features -> place -> loops -> eval
#                                                  \-> rpc -> server, client
#
# Every header is included by its path under src/: "hbrb/<module>/<file>.h".
# core and io depend on nothing outside util and the C++ library (no OpenCV,
# no gRPC); hbrb_core_io_link_check proves it at build time.

# hbrb_add_library(NAME SOURCES ... [PUBLIC deps...] [PRIVATE deps...]): the
# static library hbrb_NAME_lib (alias hbrb::NAME) of one module folder. (The
# programs own the plain names: hbrb_train, hbrb_eval, hbrb_server, ...)
function(hbrb_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC;PRIVATE" ${ARGN})
  set(_target hbrb_${name}_lib)
  add_library(${_target} STATIC ${ARG_SOURCES})
  add_library(hbrb::${name} ALIAS ${_target})
  target_include_directories(${_target} PUBLIC
    $<BUILD_INTERFACE:${HBRB_SOURCE_ROOT}> $<INSTALL_INTERFACE:include>)
  target_link_libraries(${_target} PUBLIC ${ARG_PUBLIC} PRIVATE hbrb_warnings ${ARG_PRIVATE})
endfunction()

set(HBRB_SOURCE_ROOT ${CMAKE_CURRENT_SOURCE_DIR})
# The programs (server, client, tools) land in build/bin.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
foreach(_module util core io train features place keyframes loops eval rpc server client tools)
  add_subdirectory(hbrb/${_module})
endforeach()

# Links a program against core and io alone: fails to build if either needs
# OpenCV, gRPC or any later module.
add_executable(hbrb_core_io_link_check link_check/core_io_only.cc)
target_link_libraries(hbrb_core_io_link_check PRIVATE hbrb::io hbrb_warnings)

# cmake --install and the exported package hbrb (find_package(hbrb CONFIG)).
include(${CMAKE_SOURCE_DIR}/cmake/install.cmake)
