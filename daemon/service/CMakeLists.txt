# nanoloopd: the service's main (config -> backend -> RT loop, DDS bridge, supervisor, systemd).
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_executable(nanoloopd src/nanoloopd_main.cpp src/script_runner.cpp src/supervisor.cpp src/stats_json.cpp
  $<TARGET_OBJECTS:nanoloop_alloc_counter>)
target_include_directories(nanoloopd PRIVATE include)
target_link_libraries(nanoloopd PRIVATE nanoloop::dds nanoloop::rt_loop nanoloop::loader nanoloop::tools spdlog::spdlog
  PkgConfig::SYSTEMD nanoloop_version nanoloop_warnings)
# In build/daemon/, where scripts, README and the benchmarks look for it.
set_target_properties(nanoloopd PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/daemon)
install(TARGETS nanoloopd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
