# nanoloopd (the service) and nanoloop (the client and engineer's tool), one library per role.
# The arrows point one way (README "Layout"):
#   rt, core            the RT path: no YAML, no DDS, no CLI; built alone by nanoloop_rt_path_check
#   security           DDS Security files: checks, Cyclone XML, the lab CA tool (OpenSSL)
#   loader -> core, rt, security  the YAML config, controller specs, backends, the stability gate
#   tools  -> loader    design, simulate, tracking metrics, plots
#   dds    -> loader, rt   the DDS API (IDL, topics, QoS) and the daemon's bridge
#   client -> dds api, tools   the nanoloop verbs
#   gateway -> client   `nanoloop serve`: HTTP/WebSocket for browsers and scripts (Boost.Beast)
#   service -> dds, rt, loader, tools   nanoloopd's main

# The version both programs print (--version): version.hpp, generated at every build by
# version.cmake from the project version and `git describe --always --dirty`.
set(NANOLOOP_VERSION_HPP ${CMAKE_CURRENT_BINARY_DIR}/generated/nanoloop/daemon/version.hpp)
add_custom_target(nanoloop_version_header
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DVERSION=${PROJECT_VERSION}
          -DIN=${CMAKE_CURRENT_SOURCE_DIR}/version.hpp.in -DOUT=${NANOLOOP_VERSION_HPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/version.cmake
  BYPRODUCTS ${NANOLOOP_VERSION_HPP}
  COMMENT "version.hpp (git describe)" VERBATIM)
add_library(nanoloop_version INTERFACE)
target_include_directories(nanoloop_version INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_dependencies(nanoloop_version nanoloop_version_header)

add_subdirectory(rt)
add_subdirectory(core)
add_subdirectory(security)
add_subdirectory(loader)
add_subdirectory(tools)
add_subdirectory(dds)
add_subdirectory(client)
add_subdirectory(gateway)
add_subdirectory(service)

# The RT path alone: core and rt compiled and linked with nothing but controllers, hal and the C++
# library. If a core or rt file includes a loader, DDS or CLI header, this target stops building.
add_executable(nanoloop_rt_path_check rt_path_check.cpp $<TARGET_OBJECTS:nanoloop_alloc_counter>)
target_link_libraries(nanoloop_rt_path_check PRIVATE nanoloop::rt_loop nanoloop_warnings)
