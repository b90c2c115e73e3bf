# The deployment files: the Kubernetes manifests parse-checked against the
# server's flags and the router generator (no cluster is reachable here), and
# the generated nginx configuration accepted by nginx itself.
add_test(NAME deploy_k8s_manifests
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_manifests.py ${CMAKE_SOURCE_DIR}
          $<TARGET_FILE:hbrb_server>)
set_tests_properties(deploy_k8s_manifests PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 60)
add_test(NAME deploy_nginx_config_test
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/nginx_config_test.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(deploy_nginx_config_test PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 60)
