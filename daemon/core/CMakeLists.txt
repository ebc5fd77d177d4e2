# The loop core: one cycle (commands, backend read, per-axis pipeline and safety, backend write,
# the cycle record), trajectories, identification excitation, axis state. Links the controllers'
# runtime blocks and identification signals (nanoloop::ident) and hal's interface, nothing else
# (fmt for design-time messages).
add_library(nanoloop_core STATIC
  src/loop_core.cpp
  src/axis_pipeline.cpp
  src/trajectory.cpp
  src/trajectory_spec.cpp
  src/excitation.cpp
  src/excitation_spec.cpp
)
target_include_directories(nanoloop_core PUBLIC include)
target_link_libraries(nanoloop_core PUBLIC nanoloop::controllers nanoloop::ident nanoloop::hal PRIVATE fmt::fmt nanoloop_warnings)
add_library(nanoloop::core ALIAS nanoloop_core)
