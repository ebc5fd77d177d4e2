# `nanoloop serve` against nanoloopd on loopback (Python: the standard library, python3-websocket
# for the WebSocket tests, which skip with the reason without it; python3-numpy for the module).
# One ctest per test class; nanoloopd runs its RT loop (SCHED_FIFO, spinning): alone.
# Debian's python3 (where python3-websocket and python3-numpy are), not one first on PATH.
find_program(NANOLOOP_SYSTEM_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT NANOLOOP_SYSTEM_PYTHON3)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  set(NANOLOOP_SYSTEM_PYTHON3 ${Python3_EXECUTABLE})
endif()
foreach(t SetupsAndStatus StepThroughRest Refusals Token TelemetryFrames StalledViewer PythonModule
         DecimatedViewers FrameRate KeepOffCpu)
  add_test(NAME integration_test_gateway.${t}
           COMMAND ${NANOLOOP_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/test_gateway.py ${t})
  set_tests_properties(integration_test_gateway.${t} PROPERTIES
    RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 60
    ENVIRONMENT "NANOLOOPD_BIN=$<TARGET_FILE:nanoloopd>;NANOLOOP_BIN=$<TARGET_FILE:nanoloop>;NANOLOOP_CONFIG_DIR=${PROJECT_SOURCE_DIR}/config;NANOLOOP_GATEWAY_PYTHON=${PROJECT_SOURCE_DIR}/daemon/gateway/python")
endforeach()

# The controller (AxisInfo, Bode, step) and record (HDF5) endpoints: python3-h5py, -numpy, -yaml.
foreach(t ControllerInfo ControllerTune RecordH5 RecordRefusals)
  add_test(NAME integration_test_gateway_controller.${t}
           COMMAND ${NANOLOOP_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/test_controller.py ${t})
  set_tests_properties(integration_test_gateway_controller.${t} PROPERTIES
    RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 60
    ENVIRONMENT "NANOLOOPD_BIN=$<TARGET_FILE:nanoloopd>;NANOLOOP_BIN=$<TARGET_FILE:nanoloop>;NANOLOOP_CONFIG_DIR=${PROJECT_SOURCE_DIR}/config")
endforeach()
