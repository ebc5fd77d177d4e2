# Hardware abstraction: channels, the backend interface and registry, the simulated backend and
# its plant models with fault injection. Depends on controllers/ only for the LTI maths.
add_library(nanoloop_hal STATIC
  src/channel.cpp
  src/options.cpp
  src/registry.cpp
  src/delayed_lti.cpp
  src/sensor.cpp
  src/fsm.cpp
  src/piezo_stage.cpp
  src/rigid_link.cpp
  src/point_mass.cpp
  src/faults.cpp
  src/sim_backend.cpp
)
target_include_directories(nanoloop_hal PUBLIC include)
target_link_libraries(nanoloop_hal PUBLIC nanoloop::controllers PRIVATE nanoloop_warnings)
add_library(nanoloop::hal ALIAS nanoloop_hal)
