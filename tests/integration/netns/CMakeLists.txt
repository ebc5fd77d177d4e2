# Daemon and clients on different hosts: network namespaces joined by veth pairs and a bridge,
# unicast peers, DDS Security, a 2 s outage during a move (netns_test.sh says what it checks).
# Needs root (ip netns); skips with the reason printed otherwise.
add_executable(netns_outage_client outage_client.cpp)
target_link_libraries(netns_outage_client PRIVATE nanoloop::client CLI11::CLI11 nlohmann_json::nlohmann_json
  nanoloop_warnings)
add_test(NAME netns.OutageDuringAMoveKeepsTheLoopAndCountsTheGap
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/netns_test.sh $<TARGET_FILE:nanoloopd> $<TARGET_FILE:nanoloop>
    $<TARGET_FILE:netns_outage_client> ${PROJECT_SOURCE_DIR}/config ${CMAKE_CURRENT_BINARY_DIR}/work)
# Runs nanoloopd's RT loop (SCHED_FIFO, spinning on its CPU): alone.
set_tests_properties(netns.OutageDuringAMoveKeepsTheLoopAndCountsTheGap PROPERTIES
  SKIP_RETURN_CODE 77 RUN_SERIAL TRUE LABELS "integration;netns" TIMEOUT 240)
