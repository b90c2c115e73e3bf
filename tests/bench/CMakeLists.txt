# Google Benchmark programs, one per area: tests/bench/<area>_bench.cc.
# Run: build/tests/bench/<area>_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
file(GLOB HBRB_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc)
foreach(_src ${HBRB_BENCH_SOURCES})
  get_filename_component(_name ${_src} NAME_WE)
  add_executable(${_name} ${_src} bench_support.cc)
  target_include_directories(${_name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${_name} PRIVATE hbrb_eval_lib hbrb_test_support benchmark::benchmark
                        hbrb_warnings)
  if(TARGET hbrb_client_lib)
    target_link_libraries(${_name} PRIVATE hbrb_client_lib)
  endif()
  if(TARGET hbrb_server_lib)
    target_link_libraries(${_name} PRIVATE hbrb_server_lib)
  endif()
endforeach()
# The place index before its lists were compacted, measured beside the index.
if(TARGET place_index_bench AND TARGET hbrb_place_baseline)
  target_link_libraries(place_index_bench PRIVATE hbrb_place_baseline)
endif()
