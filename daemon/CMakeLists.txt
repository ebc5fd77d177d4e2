# nanoloop (client and engineer's tool) and the loop code it shares with nanoloopd.
find_package(yaml-cpp REQUIRED)
add_library(nanoloop_tool STATIC
  src/svg_plot.cpp
  src/design_command.cpp
  src/trajectory.cpp
  src/tracking_metrics.cpp
  src/controller_spec.cpp
  src/yaml_reader.cpp
  src/config.cpp
  src/axis_pipeline.cpp
  src/loop_core.cpp
  src/simulate_command.cpp
  src/script.cpp
)
target_include_directories(nanoloop_tool PUBLIC include)
target_link_libraries(nanoloop_tool PUBLIC nanoloop::controllers nanoloop::hal yaml-cpp
  nlohmann_json::nlohmann_json fmt::fmt CLI11::CLI11 PRIVATE nanoloop_warnings)

add_executable(nanoloop src/nanoloop_main.cpp)
target_link_libraries(nanoloop PRIVATE nanoloop_tool nanoloop_warnings)
install(TARGETS nanoloop RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Real-time infrastructure for the RT thread (rings, seqlock, histograms, timer, thread setup).
find_package(Threads REQUIRED)
add_library(nanoloop_rt STATIC
  src/rt/histogram.cpp
  src/rt/thread_setup.cpp
  src/rt/page_faults.cpp
)
target_include_directories(nanoloop_rt PUBLIC include)
target_link_libraries(nanoloop_rt PUBLIC Threads::Threads PRIVATE nanoloop_warnings)
add_library(nanoloop::rt ALIAS nanoloop_rt)
# Per-thread allocation counting (replaces operator new/delete and glibc's malloc family for the
# whole program that links it): an OBJECT library so its definitions are always linked in.
add_library(nanoloop_alloc_counter OBJECT src/rt/alloc_counter.cpp)
target_include_directories(nanoloop_alloc_counter PUBLIC include)
target_link_libraries(nanoloop_alloc_counter PRIVATE nanoloop_warnings)
add_library(nanoloop::alloc_counter ALIAS nanoloop_alloc_counter)

# nanoloopd: the service. The loop library is separate so tests can run the RT loop in-process.
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_library(nanoloop_rtloop STATIC src/rt_loop.cpp)
target_link_libraries(nanoloop_rtloop PUBLIC nanoloop_tool nanoloop::rt PRIVATE nanoloop_warnings)
add_executable(nanoloopd src/nanoloopd_main.cpp $<TARGET_OBJECTS:nanoloop_alloc_counter>)
target_link_libraries(nanoloopd PRIVATE nanoloop_rtloop spdlog::spdlog PkgConfig::SYSTEMD nanoloop_warnings)
install(TARGETS nanoloopd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
