# Command-line tools over the libraries: hbrb_convert, hbrb_inspect,
# hbrb_train, hbrb_eval (and hbrb_loop_eval, its "loops" command).
foreach(_name hbrb_convert hbrb_inspect hbrb_train hbrb_eval hbrb_loop_eval)
  add_executable(${_name} ${_name}.cc)
  target_link_libraries(${_name} PRIVATE hbrb_eval_lib hbrb_warnings spdlog::spdlog)
  install(TARGETS ${_name} RUNTIME DESTINATION bin)
endforeach()
