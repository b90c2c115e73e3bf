# cmake --install: headers, libraries, programs and the .proto files under a
# prefix, with the CMake package hbrb (find_package(hbrb CONFIG REQUIRED)):
#   hbrb::client  the gRPC client: the C++11 API for SLAM systems
#                 (hbrb/dbow2_compat.h) and the C++20 client (hbrb/client/client.h)
#   hbrb::core    the vocabulary itself (C++20 headers), no gRPC, no OpenCV
#   hbrb::io      every vocabulary file format, on core
# and the libraries they stand on (hbrb::util, hbrb::train, hbrb::features,
# hbrb::place, hbrb::keyframes, hbrb::loops, hbrb::rpc, hbrb::proto).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(HBRB_EXPORTED_LIBRARIES util core io train features place keyframes loops rpc client)
foreach(_module ${HBRB_EXPORTED_LIBRARIES})
  set_target_properties(hbrb_${_module}_lib PROPERTIES EXPORT_NAME ${_module})
endforeach()
set_target_properties(hbrb_proto PROPERTIES EXPORT_NAME proto)
# Linked privately by every library (warning flags only); exported because a
# static library's private links are part of its link interface.
set_target_properties(hbrb_warnings PROPERTIES EXPORT_NAME warnings)

list(TRANSFORM HBRB_EXPORTED_LIBRARIES PREPEND hbrb_ OUTPUT_VARIABLE _targets)
list(TRANSFORM _targets APPEND _lib)
install(TARGETS ${_targets} hbrb_proto hbrb_warnings
        EXPORT hbrbTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS hbrb_convert hbrb_inspect hbrb_train hbrb_eval hbrb_loop_eval
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Headers by their include paths ("hbrb/<module>/x.h", "hbrb/dbow2_compat.h"),
# the generated messages and stubs ("hbrb/v1/hbrb.pb.h", ...), the .proto files.
install(DIRECTORY ${HBRB_SOURCE_ROOT}/hbrb DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.h")
install(DIRECTORY ${HBRB_PROTO_OUT}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.pb.h")
install(DIRECTORY ${HBRB_PROTO_DIR}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/hbrb/proto
        FILES_MATCHING PATTERN "*.proto")

set(_config_dir ${CMAKE_INSTALL_LIBDIR}/cmake/hbrb)
install(EXPORT hbrbTargets NAMESPACE hbrb:: DESTINATION ${_config_dir})
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/hbrbConfig.cmake.in
                              ${CMAKE_BINARY_DIR}/hbrbConfig.cmake
                              INSTALL_DESTINATION ${_config_dir})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/hbrbConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/hbrbConfig.cmake ${CMAKE_BINARY_DIR}/hbrbConfigVersion.cmake
        DESTINATION ${_config_dir})
