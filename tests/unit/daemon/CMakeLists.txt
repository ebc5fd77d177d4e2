nanoloop_add_test(daemon_test_svg_plot SOURCES test_svg_plot.cpp LIBS nanoloop::tools)
nanoloop_add_test(daemon_test_design_cli SOURCES test_design_cli.cpp LIBS nlohmann_json::nlohmann_json nanoloop_test_support)
target_compile_definitions(daemon_test_design_cli PRIVATE NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_design_cli nanoloop)
nanoloop_add_test(daemon_test_trajectory SOURCES test_trajectory.cpp
  LIBS nanoloop::tools nanoloop::alloc_counter)
nanoloop_add_test(daemon_test_tracking_metrics SOURCES test_tracking_metrics.cpp LIBS nanoloop::tools)
foreach(t test_config test_simulate)
  nanoloop_add_test(daemon_${t} SOURCES ${t}.cpp LIBS nanoloop::tools nanoloop_test_support)
  target_compile_definitions(daemon_${t} PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
endforeach()
nanoloop_add_test(daemon_test_safety SOURCES test_safety.cpp LIBS nanoloop::tools nanoloop_test_support)
nanoloop_add_test(daemon_test_axis_pipeline SOURCES test_axis_pipeline.cpp LIBS nanoloop::tools)
nanoloop_add_test(daemon_test_safety_gate SOURCES test_safety_gate.cpp LIBS nanoloop::tools nanoloop_test_support)
target_compile_definitions(daemon_test_safety_gate PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
# simulate's command line (exit codes, the trip report on stderr, --csv -) from the built tool.
target_compile_definitions(daemon_test_simulate PRIVATE NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_simulate nanoloop)
nanoloop_add_test(daemon_test_log_limiter SOURCES test_log_limiter.cpp LIBS nanoloop::tools)
target_include_directories(daemon_test_log_limiter PRIVATE ${PROJECT_SOURCE_DIR}/daemon/service/include)
nanoloop_add_test(daemon_test_plots SOURCES test_plots.cpp LIBS nanoloop::tools)
nanoloop_add_test(daemon_test_measured_loop SOURCES test_measured_loop.cpp LIBS nanoloop::tools)
nanoloop_add_test(daemon_test_excitation SOURCES test_excitation.cpp LIBS nanoloop::core nanoloop::ident nanoloop::alloc_counter)
nanoloop_add_test(daemon_test_controller_params SOURCES test_controller_params.cpp LIBS nanoloop::tools)
# DDS Security files, the lab CA tool and the daemon's safe default (nanoloopd --check).
nanoloop_add_test(daemon_test_security_files SOURCES test_security_files.cpp LIBS nanoloop::loader)
target_compile_definitions(daemon_test_security_files PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config"
  NANOLOOP_SOURCE_DIR="${PROJECT_SOURCE_DIR}" NANOLOOPD_BIN="$<TARGET_FILE:nanoloopd>")
add_dependencies(daemon_test_security_files nanoloopd)
nanoloop_add_test(daemon_test_identify SOURCES test_identify.cpp LIBS nanoloop::tools nanoloop_test_support)
target_compile_definitions(daemon_test_identify PRIVATE NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_identify nanoloop)
nanoloop_add_test(daemon_test_autotune SOURCES test_autotune.cpp LIBS nlohmann_json::nlohmann_json nanoloop_test_support)
target_compile_definitions(daemon_test_autotune PRIVATE NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_autotune nanoloop)
# limits.plausibility on the simulated FSM's fault injection; counts heap use on the RT path.
nanoloop_add_test(daemon_test_plausibility SOURCES test_plausibility.cpp LIBS nanoloop::tools nanoloop::alloc_counter)
nanoloop_add_test(daemon_test_axis_lookup SOURCES test_axis_lookup.cpp LIBS nanoloop::tools)
target_compile_definitions(daemon_test_axis_lookup PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config"
  NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_axis_lookup nanoloop)
# The feedforward table in the loop (feedforward.hpp): sample sync, the swap at a period boundary,
# limits and trips, no allocation on the RT path.
nanoloop_add_test(daemon_test_feedforward SOURCES test_feedforward.cpp LIBS nanoloop::core nanoloop::alloc_counter)
# simulate --learn on the simulated piezo stage: the law's fixed point, hysteresis, PVPF/PPF, tables.
nanoloop_add_test(daemon_test_feedforward_learning SOURCES test_feedforward_learning.cpp LIBS nanoloop::tools nanoloop_test_support)
target_compile_definitions(daemon_test_feedforward_learning PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config"
  NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_feedforward_learning nanoloop)
# Model-inversion feedforward on the simulated piezo stage and FSM: the smooth step's error, the
# table's end from the config, a model 20 % off, the refusals.
nanoloop_add_test(daemon_test_inversion_feedforward SOURCES test_inversion_feedforward.cpp LIBS nanoloop::tools nanoloop::alloc_counter)
target_compile_definitions(daemon_test_inversion_feedforward PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
