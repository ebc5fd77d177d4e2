# The DDS side. nanoloop_dds_api: the RAII layer over the Cyclone C API, topic names and QoS,
# the protocol helpers (dds.hpp, protocol.hpp) and the generated types: what clients link.
# nanoloop_dds: the daemon's bridge on top (request handler, reader and publisher threads).
# The generated C of nanoloop_msgs is compiled once, as C and without the project's C++ warning
# set, into nanoloop_dds_api; consumers get its header from there and must not link
# nanoloop_msgs again.
find_package(CycloneDDS REQUIRED)
idlc_generate(TARGET nanoloop_msgs FILES idl/nanoloop.idl)
target_link_libraries(nanoloop_msgs INTERFACE CycloneDDS::ddsc)
enable_language(C)
add_library(nanoloop_msgs_objects OBJECT)
target_link_libraries(nanoloop_msgs_objects PRIVATE nanoloop_msgs)
add_library(nanoloop_dds_api STATIC src/dds.cpp src/protocol.cpp $<TARGET_OBJECTS:nanoloop_msgs_objects>)
target_include_directories(nanoloop_dds_api PUBLIC include $<TARGET_PROPERTY:nanoloop_msgs,INTERFACE_INCLUDE_DIRECTORIES>)
target_link_libraries(nanoloop_dds_api PUBLIC CycloneDDS::ddsc fmt::fmt nanoloop::hal PRIVATE nanoloop_warnings)
add_dependencies(nanoloop_dds_api nanoloop_msgs_objects)
add_library(nanoloop::dds_api ALIAS nanoloop_dds_api)
# The AxisInfo topic to and from the loader's ControllerInfo: the daemon's side and the clients'.
add_library(nanoloop_dds_info STATIC src/axis_info.cpp)
target_link_libraries(nanoloop_dds_info PUBLIC nanoloop::dds_api nanoloop::loader PRIVATE nanoloop_warnings)
add_library(nanoloop::dds_info ALIAS nanoloop_dds_info)
add_library(nanoloop_dds STATIC src/request_handler.cpp src/bridge.cpp src/inversion_feedforward.cpp src/learner.cpp)
target_link_libraries(nanoloop_dds PUBLIC nanoloop::dds_api nanoloop::dds_info nanoloop::rt_loop nanoloop::loader PRIVATE nanoloop_warnings)
add_library(nanoloop::dds ALIAS nanoloop_dds)
