# The configuration (YAML), the controller specs, the --run script, the backends (simulator and
# drivers) and the stability gate: everything that turns a file into a loop setup.
find_package(yaml-cpp REQUIRED)
add_library(nanoloop_loader STATIC
  src/yaml_reader.cpp
  src/config.cpp
  src/controller_spec.cpp
  src/controller_params.cpp
  src/controller_info.cpp
  src/safety_gate.cpp
  src/script.cpp
  src/backends.cpp
  src/inversion_feedforward.cpp
  src/feedforward_file.cpp
  src/learning_law.cpp
)
target_include_directories(nanoloop_loader PUBLIC include)
target_link_libraries(nanoloop_loader PUBLIC nanoloop::security nanoloop::core nanoloop::rt nanoloop::controllers nanoloop::hal_sim
  nanoloop::drivers_can nanoloop::drivers_daq yaml-cpp nlohmann_json::nlohmann_json fmt::fmt PRIVATE nanoloop_warnings)
add_library(nanoloop::loader ALIAS nanoloop_loader)
