# The DDS side of nanoloopd: the RAII layer and QoS, the protocol helpers, the validation of
# every sample, and one in-process loopback test of the bridge (each test on its own domain id).
nanoloop_add_test(dds_test_protocol SOURCES test_protocol.cpp LIBS nanoloop_dds_api)
# (the loop library needs the allocation counter linked, as nanoloopd has it)
nanoloop_add_test(dds_test_request_handler SOURCES test_request_handler.cpp LIBS nanoloop::dds nanoloop::alloc_counter)
nanoloop_add_test(dds_test_learning_requests SOURCES test_learning_requests.cpp LIBS nanoloop::dds nanoloop::alloc_counter)
nanoloop_add_test(dds_test_dds_config SOURCES test_dds_config.cpp LIBS nanoloop::dds nanoloop::alloc_counter
  nanoloop_test_support)
nanoloop_add_test(dds_test_qos SOURCES test_qos.cpp LIBS nanoloop_dds_api)
# Runs the RT loop (SCHED_FIFO when allowed) at 50 kHz: alone, like the other RT tests.
nanoloop_add_test(dds_test_bridge_loopback SOURCES test_bridge_loopback.cpp LIBS nanoloop::dds nanoloop::alloc_counter SERIAL)
# AxisInfo to the IDL's sample and back (yaml-cpp reads the configs' numbers directly).
nanoloop_add_test(dds_test_axis_info SOURCES test_axis_info.cpp LIBS nanoloop::dds_info)
foreach(t dds_test_request_handler dds_test_learning_requests dds_test_qos dds_test_bridge_loopback
  dds_test_axis_info)
  target_compile_definitions(${t} PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
endforeach()

# An attacker's writer from the IDL without its bounds (attack/): idlc's C, renamed
# unbounded_msg_* so that it links next to the real types, and without XTypes type information
# (as a peer of an older DDS implementation sends it): matched by type name, so its samples
# reach the daemon's readers, where Cyclone deserializes them with the real, bounded types.
find_package(CycloneDDS REQUIRED)
enable_language(C)
find_program(NANOLOOP_IDLC idlc REQUIRED)
set(attack_dir ${CMAKE_CURRENT_BINARY_DIR}/attack)
add_custom_command(
  OUTPUT ${attack_dir}/nanoloop_unbounded.c ${attack_dir}/nanoloop_unbounded.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${attack_dir}
  COMMAND ${NANOLOOP_IDLC} -o ${attack_dir} ${CMAKE_CURRENT_SOURCE_DIR}/attack/nanoloop_unbounded.idl
  COMMAND sed -i -e "s/nanoloop_msg_/unbounded_msg_/g" -e "s/NANOLOOP_MSG_/UNBOUNDED_MSG_/g"
          ${attack_dir}/nanoloop_unbounded.c ${attack_dir}/nanoloop_unbounded.h
  COMMAND sed -i -e "s/DDS_TOPIC_XTYPES_METADATA/0u/"
          -e "s/[.]type_information = {[^}]*}/.type_information = { .data = NULL, .sz = 0u }/"
          -e "s/[.]type_mapping = {[^}]*}/.type_mapping = { .data = NULL, .sz = 0u }/"
          ${attack_dir}/nanoloop_unbounded.c
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/attack/nanoloop_unbounded.idl
  VERBATIM)
add_library(nanoloop_attack_writer STATIC attack/attack_writer.cpp ${attack_dir}/nanoloop_unbounded.c)
target_include_directories(nanoloop_attack_writer PUBLIC attack PRIVATE ${attack_dir})
target_link_libraries(nanoloop_attack_writer PUBLIC CycloneDDS::ddsc)
target_link_libraries(dds_test_bridge_loopback PRIVATE nanoloop_attack_writer)
