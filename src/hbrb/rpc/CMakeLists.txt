# rpc: the hbrb.v1 API in C++.
#
# hbrb_proto: C++ messages and gRPC stubs generated from hbrb/v1/hbrb.proto (and
# the standard health protocol, for clients that probe it), into the build tree.
find_program(HBRB_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
set(HBRB_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen CACHE INTERNAL "generated proto code")
file(MAKE_DIRECTORY ${HBRB_PROTO_OUT})

set(HBRB_PROTO_ROOT ${CMAKE_SOURCE_DIR}/proto)
set(HBRB_PROTO_FILES hbrb/v1/hbrb.proto hbrb/v1/keyframes.proto grpc/health/v1/health.proto)
set(HBRB_PROTO_SOURCES)
foreach(_proto ${HBRB_PROTO_FILES})
  string(REGEX REPLACE "\\.proto$" "" _stem ${_proto})
  set(_outputs ${HBRB_PROTO_OUT}/${_stem}.pb.cc ${HBRB_PROTO_OUT}/${_stem}.pb.h
               ${HBRB_PROTO_OUT}/${_stem}.grpc.pb.cc ${HBRB_PROTO_OUT}/${_stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${_outputs}
    COMMAND protobuf::protoc
      --proto_path=${HBRB_PROTO_ROOT}
      --cpp_out=${HBRB_PROTO_OUT}
      --grpc_out=${HBRB_PROTO_OUT}
      --plugin=protoc-gen-grpc=${HBRB_GRPC_CPP_PLUGIN}
      ${HBRB_PROTO_ROOT}/${_proto}
    DEPENDS ${HBRB_PROTO_ROOT}/${_proto}
    COMMENT "Generating C++ code for ${_proto}"
    VERBATIM)
  list(APPEND HBRB_PROTO_SOURCES ${_outputs})
endforeach()

add_library(hbrb_proto STATIC ${HBRB_PROTO_SOURCES})
target_include_directories(hbrb_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${HBRB_PROTO_OUT}>
                           $<INSTALL_INTERFACE:include>)
target_link_libraries(hbrb_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Directory holding the .proto files, for tools that generate other stubs.
set(HBRB_PROTO_DIR ${HBRB_PROTO_ROOT} CACHE INTERNAL "hbrb .proto root")

# hbrb_rpc_lib: proto <-> library conversions, shared by the server and client; the
# one place where v1:: messages meet library types.
hbrb_add_library(rpc
  SOURCES convert.cc keyframe_convert.cc
  PUBLIC hbrb_proto hbrb_loops_lib hbrb_train_lib hbrb_keyframes_lib)
