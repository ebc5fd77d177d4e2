# The simulated backend ("sim"): the papers' plants discretized exactly, the sensor model, fault
# injection. A backend like the drivers', behind the same interface.
add_library(nanoloop_hal_sim STATIC
  src/delayed_lti.cpp
  src/sensor.cpp
  src/fsm.cpp
  src/piezo_stage.cpp
  src/rigid_link.cpp
  src/point_mass.cpp
  src/faults.cpp
  src/sim_backend.cpp
  src/builtin_backends.cpp
)
target_include_directories(nanoloop_hal_sim PUBLIC include)
target_link_libraries(nanoloop_hal_sim PUBLIC nanoloop::hal PRIVATE fmt::fmt nanoloop_warnings)
add_library(nanoloop::hal_sim ALIAS nanoloop_hal_sim)
