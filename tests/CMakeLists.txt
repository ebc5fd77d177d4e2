include(GoogleTest)

# nanoloop_add_test(NAME SOURCES source... LIBS lib... [SERIAL])
# SERIAL: the tests run a real-time loop (SCHED_FIFO, spinning on one CPU); two at once would
# share the CPU and measure each other, so ctest runs them alone.
function(nanoloop_add_test name)
  cmake_parse_arguments(T "SERIAL" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main nanoloop_warnings)
  if(T_SERIAL)
    gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_TIMEOUT 60 PROPERTIES RUN_SERIAL TRUE)
  else()
    gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

# Helpers shared by tests of different folders (tests/support/): include them as
# "support/<name>.hpp". Header-only; a test links what the helper uses itself.
add_library(nanoloop_test_support INTERFACE)
target_include_directories(nanoloop_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(unit/controllers)
add_subdirectory(unit/controllers/ident)
add_subdirectory(unit/hal)
add_subdirectory(unit/daemon)
add_subdirectory(unit/rt)
add_subdirectory(integration/systemd)
add_subdirectory(integration/daemon)
add_subdirectory(unit/drivers/can)
add_subdirectory(fuzz/can)
add_subdirectory(unit/drivers/daq)
add_subdirectory(fuzz/daq)
add_subdirectory(unit/dds)
add_subdirectory(integration/dds)
add_subdirectory(integration/security)
if(NANOLOOP_BUILD_BENCH)
  add_subdirectory(bench)
endif()
add_subdirectory(integration/web)
