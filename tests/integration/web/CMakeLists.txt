# The dashboard (daemon/gateway/www) in Debian's chromium, headless, over the DevTools protocol
# (Python with python3-websocket: NANOLOOP_TEST_PYTHON), against nanoloopd and `nanoloop serve`.
# Skipped, with the reason printed, where chromium, python3-websocket or the gateway is missing.
# Screenshots: build/tests/integration/web/dashboard/*.png.
if(NOT DEFINED NANOLOOP_TEST_PYTHON)
  set(NANOLOOP_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH "Python with Debian's python3-h5py, -numpy, -websocket for the Python tests")
endif()
add_test(NAME integration_test_dashboard
  COMMAND ${NANOLOOP_TEST_PYTHON} ${PROJECT_SOURCE_DIR}/tests/integration/web/test_dashboard.py
    $<TARGET_FILE:nanoloopd> $<TARGET_FILE:nanoloop> ${PROJECT_SOURCE_DIR}/config
    ${PROJECT_SOURCE_DIR}/daemon/gateway/www ${CMAKE_CURRENT_BINARY_DIR}/dashboard)
set_tests_properties(integration_test_dashboard PROPERTIES RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 90)
