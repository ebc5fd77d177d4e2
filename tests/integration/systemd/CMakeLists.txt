# systemd-analyze verify on the generated units, with their ExecStart= pointed at a stand-in
# (nanoloopd is not installed at test time); prints the systemd-analyze security exposure.
get_property(units GLOBAL PROPERTY NANOLOOP_SYSTEMD_UNITS)
get_property(sysusers GLOBAL PROPERTY NANOLOOP_SYSUSERS_FILE)
if(NOT units)
  message(FATAL_ERROR "tests/integration/systemd: add_subdirectory(systemd) must come before tests")
endif()

add_test(NAME systemd.UnitsPassVerifyAndSecurityIsReported
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/verify_units.sh
    ${CMAKE_CURRENT_BINARY_DIR}/work ${sysusers} ${units})
# 77: systemd-analyze is not installed here; the script says so.
set_tests_properties(systemd.UnitsPassVerifyAndSecurityIsReported PROPERTIES
  SKIP_RETURN_CODE 77
  LABELS "integration;systemd"
  TIMEOUT 60)

# nanoloopd --ip-policy: the IPAddressAllow= drop-in from a Cyclone config's peers.
add_test(NAME systemd.IpPolicyAllowsExactlyTheConfiguredPeers
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/ip_policy.sh $<TARGET_FILE:nanoloopd>
    ${CMAKE_CURRENT_BINARY_DIR}/ip-policy ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml ${units})
set_tests_properties(systemd.IpPolicyAllowsExactlyTheConfiguredPeers PROPERTIES
  LABELS "integration;systemd"
  TIMEOUT 60)
