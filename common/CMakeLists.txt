# hbrb_common: the vocabulary library. Knows nothing of gRPC.
file(GLOB HBRB_COMMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
list(FILTER HBRB_COMMON_SOURCES EXCLUDE REGEX ".*_(avx2|avx512)\\.cc$")

# Kernels compiled for one instruction set each; chosen at run time.
add_library(hbrb_simd_avx2 OBJECT src/kernels_avx2.cc)
target_compile_options(hbrb_simd_avx2 PRIVATE -mavx2 -mpopcnt -mbmi2 -mfma)
add_library(hbrb_simd_avx512 OBJECT src/kernels_avx512.cc)
target_compile_options(hbrb_simd_avx512 PRIVATE -mavx512f -mavx512vl -mavx512bw
                       -mavx512vpopcntdq -mpopcnt -mbmi2)
foreach(_t hbrb_simd_avx2 hbrb_simd_avx512)
  target_include_directories(${_t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(${_t} PRIVATE hbrb_warnings)
endforeach()

add_library(hbrb_common STATIC ${HBRB_COMMON_SOURCES}
            $<TARGET_OBJECTS:hbrb_simd_avx2> $<TARGET_OBJECTS:hbrb_simd_avx512>)
target_include_directories(hbrb_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                           PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(hbrb_common
  PUBLIC Threads::Threads ${OpenCV_LIBS}
  PRIVATE hbrb_warnings ZLIB::ZLIB Eigen3::Eigen spdlog::spdlog)
target_compile_definitions(hbrb_common PUBLIC HBRB_VERSION="${PROJECT_VERSION}")

file(GLOB HBRB_TOOL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tools/*.cc)
foreach(_src ${HBRB_TOOL_SOURCES})
  get_filename_component(_name ${_src} NAME_WE)
  add_executable(${_name} ${_src})
  target_link_libraries(${_name} PRIVATE hbrb_common hbrb_warnings spdlog::spdlog)
  install(TARGETS ${_name} RUNTIME DESTINATION bin)
endforeach()
