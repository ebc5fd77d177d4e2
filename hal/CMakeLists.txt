# Hardware abstraction. The interface (nanoloop::hal): channels, options, the backend interface
# and registry; what the loop core sees of any hardware. Depends on controllers/ only for the LTI
# types (a backend's linear_model).
add_library(nanoloop_hal STATIC
  src/channel.cpp
  src/options.cpp
  src/registry.cpp
)
target_include_directories(nanoloop_hal PUBLIC include)
target_link_libraries(nanoloop_hal PUBLIC nanoloop::controllers PRIVATE fmt::fmt nanoloop_warnings)
add_library(nanoloop::hal ALIAS nanoloop_hal)

# The simulated backend and its plants (hal/sim/): sim/README.md.
add_subdirectory(sim)
