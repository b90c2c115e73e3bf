# The client library against real servers: DBoW2-typed transforms (local and
# remote), the vocabulary pin, and ORB-SLAM's keyframe database as a service
# against the brute-force reference of tests/keyframes.
hbrb_add_gtest(hbrb_client_test
  SOURCES dbow2_compat_test.cc keyframe_service_test.cc routing_test.cc
  LIBS hbrb_server_lib hbrb_client_lib hbrb_loops_test_support)
target_include_directories(hbrb_client_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../keyframes)

# The installed package: cmake --install into a folder of the build tree, then a
# project outside hbrb (consumer/) configured against it at C++11 and C++14
# talks to the installed hbrb_server on loopback.
set(_prefix ${CMAKE_CURRENT_BINARY_DIR}/installed)
# A real ORB vocabulary where the shared data has it, else the tiny seed tree.
set(_consumer_vocabulary ${HBRB_DATA_DIR}/interop/dbow3-k10L5/vocabulary.yml.gz)
if(NOT EXISTS ${_consumer_vocabulary})
  set(_consumer_vocabulary ${CMAKE_SOURCE_DIR}/tests/fuzz/seeds/orbslam_text/tiny.txt)
endif()
add_test(NAME client_package_install
  COMMAND ${CMAKE_COMMAND} -E env sh -c "rm -rf \"$0\" && \"$1\" --install \"$2\" --prefix \"$0\""
          ${_prefix} ${CMAKE_COMMAND} ${CMAKE_BINARY_DIR})
set_tests_properties(client_package_install PROPERTIES FIXTURES_SETUP hbrb_installed TIMEOUT 300)
# A sanitized build installs sanitized libraries, which a plain outside project
# cannot link: the consumer builds run in the plain builds only.
if(HBRB_SANITIZE)
  set(_consumer_standards "")
else()
  set(_consumer_standards 11 14)
endif()
foreach(_standard ${_consumer_standards})
  add_test(NAME client_package_cxx${_standard}
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/consumer_test.sh ${_prefix}
            ${CMAKE_CURRENT_SOURCE_DIR}/consumer ${_standard}
            ${CMAKE_CURRENT_BINARY_DIR}/consumer${_standard}
            ${_consumer_vocabulary})
  set_tests_properties(client_package_cxx${_standard} PROPERTIES
    FIXTURES_REQUIRED hbrb_installed TIMEOUT 600
    PASS_REGULAR_EXPRESSION "hbrb consumer \\(C\\+\\+${_standard}\\)")
endforeach()

# The example robot walks the RTAB-Map sequence: it must close verified loops,
# and every loop it prints must be a true one by the ground truth.
add_test(NAME client_orbslam_robot
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/robot_test.sh $<TARGET_FILE:hbrb_server>
          $<TARGET_FILE:hbrb_orbslam_robot> ${HBRB_DATA_DIR})
set_tests_properties(client_orbslam_robot PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
  PASS_REGULAR_EXPRESSION "verified loops: [1-9][0-9]*, true: [1-9][0-9]*, false: 0")
