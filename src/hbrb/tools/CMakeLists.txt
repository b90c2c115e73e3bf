# Command-line tools over the libraries: hbrb_convert, hbrb_inspect,
# hbrb_train, hbrb_eval (and hbrb_loop_eval, its "loops" command). Their
# command lines are parsed by CLI11 (header-only); nlohmann-json reads the
# training statistics and writes every --json document.
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
foreach(_name hbrb_convert hbrb_inspect hbrb_train hbrb_eval hbrb_loop_eval)
  add_executable(${_name} ${_name}.cc)
  target_link_libraries(${_name} PRIVATE hbrb_eval_lib hbrb_warnings spdlog::spdlog CLI11::CLI11
                        nlohmann_json::nlohmann_json)
  target_compile_definitions(${_name} PRIVATE HBRB_VERSION="${PROJECT_VERSION}")
  install(TARGETS ${_name} RUNTIME DESTINATION bin)
endforeach()
# hbrb_client (defined in ../client) prints --json with nlohmann-json too.
target_link_libraries(hbrb_client PRIVATE nlohmann_json::nlohmann_json)
