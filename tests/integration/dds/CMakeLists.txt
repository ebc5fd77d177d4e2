# The `nanoloop` client against nanoloopd over DDS on loopback (fork/exec of both built binaries).
# Every participant uses config/cyclonedds-loopback.xml; each test has its own domain id (210-230).

# The client's bookkeeping without a daemon (sequence gaps, records, move start, CSV).
nanoloop_add_test(integration_test_client_telemetry SOURCES test_client_telemetry.cpp LIBS nanoloop::client)
target_compile_definitions(integration_test_client_telemetry PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")

# nanoloopd runs its RT loop (SCHED_FIFO, spinning on its CPU): alone.
# (nanoloop::tools and the test support: the analytic step prediction, support/loop_prediction.hpp)
nanoloop_add_test(integration_test_client_dds SOURCES test_client_dds.cpp
  LIBS nlohmann_json::nlohmann_json nanoloop::tools nanoloop_test_support SERIAL)
target_compile_definitions(integration_test_client_dds PRIVATE
  NANOLOOPD_BIN="$<TARGET_FILE:nanoloopd>"
  NANOLOOP_BIN="$<TARGET_FILE:nanoloop>"
  NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config"
  NANOLOOP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  NANOLOOP_PROJECT_VERSION="${PROJECT_VERSION}")
add_dependencies(integration_test_client_dds nanoloopd nanoloop)

# The loopback config's MaxSampleSize bounds what a peer can make Cyclone reassemble.
add_test(NAME dds.MaxSampleSizeDropsOversizeSamplesFromAPeer
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/max_sample_size.sh ${PROJECT_SOURCE_DIR}/config/cyclonedds-loopback.xml
    ${CMAKE_CURRENT_BINARY_DIR}/max-sample-size)
set_tests_properties(dds.MaxSampleSizeDropsOversizeSamplesFromAPeer PROPERTIES
  SKIP_RETURN_CODE 77 LABELS "integration;dds" TIMEOUT 60)
# `nanoloop record --csv --h5` in one run: every HDF5 sample against the CSV, the attributes against
# the config (Python with Debian's python3-h5py, numpy, yaml: /usr/bin/python3, not a virtualenv's;
# skipped, with the reason printed, where they are missing).
set(NANOLOOP_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH "Python with Debian's python3-h5py, -numpy, -websocket for the Python tests")
add_test(NAME integration_test_record_h5
  COMMAND ${NANOLOOP_TEST_PYTHON} ${PROJECT_SOURCE_DIR}/tests/integration/dds/test_record_h5.py
    $<TARGET_FILE:nanoloopd> $<TARGET_FILE:nanoloop> ${PROJECT_SOURCE_DIR}/config
    ${CMAKE_CURRENT_BINARY_DIR}/record_h5 ${PROJECT_VERSION})
set_tests_properties(integration_test_record_h5 PROPERTIES RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 60)

# Learning feedforward on the daemon: `move --learn` against nanoloopd (domains 185-186); the
# simulator's numbers from nanoloop::tools in the test itself.
nanoloop_add_test(integration_test_learn_dds SOURCES test_learn_dds.cpp
  LIBS nlohmann_json::nlohmann_json nanoloop::tools nanoloop_test_support SERIAL)
target_compile_definitions(integration_test_learn_dds PRIVATE
  NANOLOOPD_BIN="$<TARGET_FILE:nanoloopd>"
  NANOLOOP_BIN="$<TARGET_FILE:nanoloop>"
  NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
add_dependencies(integration_test_learn_dds nanoloopd nanoloop)
