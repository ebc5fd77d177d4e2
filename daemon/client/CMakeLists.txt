# `nanoloop`: the client verbs (status, arm, move, record, scope, tune, select, ...) over the DDS
# API, and the offline tools (design, simulate). Knows no bridge and no RT loop.
add_library(nanoloop_client STATIC
  src/session.cpp
  src/telemetry.cpp
  src/status_view.cpp
  src/axis_info.cpp
  src/commands.cpp
  src/telemetry_commands.cpp
  src/security_commands.cpp
  src/learn_commands.cpp
  src/h5_writer.cpp
)
# `nanoloop record --h5`: the HDF5 C library (Debian's libhdf5-dev), in h5_writer.cpp only.
find_package(HDF5 REQUIRED COMPONENTS C)
target_include_directories(nanoloop_client PUBLIC include)
target_link_libraries(nanoloop_client PUBLIC nanoloop::dds_api nanoloop::dds_info nanoloop::tools nanoloop::security PRIVATE HDF5::HDF5 nanoloop_version nanoloop_warnings)
add_library(nanoloop::client ALIAS nanoloop_client)

add_executable(nanoloop src/nanoloop_main.cpp)
target_link_libraries(nanoloop PRIVATE nanoloop::client nanoloop::gateway nanoloop::tools nanoloop_version nanoloop_warnings)
# In build/daemon/, where scripts, README and the benchmarks look for it.
set_target_properties(nanoloop PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/daemon)
install(TARGETS nanoloop RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
