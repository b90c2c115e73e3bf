# hbrb_client_lib: the C++ client of the service; hbrb_client: its command line.
add_library(hbrb_client_lib STATIC src/client.cc src/images.cc)
target_include_directories(hbrb_client_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hbrb_client_lib
  PUBLIC hbrb_proto_convert hbrb_proto hbrb_common gRPC::grpc++
  PRIVATE hbrb_warnings ${OpenCV_LIBS})

add_executable(hbrb_client src/main.cc)
target_link_libraries(hbrb_client PRIVATE hbrb_client_lib hbrb_warnings)
install(TARGETS hbrb_client RUNTIME DESTINATION bin)
