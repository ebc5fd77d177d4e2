# DDS Security end to end on loopback: nanoloopd and `nanoloop` as built, with a lab CA made by
# the project's tool in a temporary directory; attackers as raw DDS participants (child
# processes). Domains 191-194. The daemon runs its RT loop: alone.
nanoloop_add_test(integration_test_security SOURCES test_security.cpp
  LIBS nanoloop::dds_api nanoloop::security nlohmann_json::nlohmann_json nanoloop_test_support SERIAL)
target_compile_definitions(integration_test_security PRIVATE
  NANOLOOPD_BIN="$<TARGET_FILE:nanoloopd>"
  NANOLOOP_BIN="$<TARGET_FILE:nanoloop>"
  NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
add_dependencies(integration_test_security nanoloopd nanoloop)
