# The engineer's offline tools: design, simulate, identify (and the model file), tracking metrics, SVG plots.
add_library(nanoloop_tools STATIC
  src/svg_plot.cpp
  src/design_command.cpp
  src/tracking_metrics.cpp
  src/simulate_command.cpp
  src/trip_report.cpp
  src/model_file.cpp
  src/measured_loop.cpp
  src/autotune.cpp
  src/autotune_command.cpp
  src/identify.cpp
  src/identify_command.cpp
  src/feedforward_learning.cpp
  src/inversion_simulation.cpp
)
target_include_directories(nanoloop_tools PUBLIC include)
target_link_libraries(nanoloop_tools PUBLIC nanoloop::loader nanoloop::ident nlohmann_json::nlohmann_json fmt::fmt CLI11::CLI11
  PRIVATE nanoloop_warnings)
add_library(nanoloop::tools ALIAS nanoloop_tools)
