nanoloop_add_test(daemon_test_svg_plot SOURCES test_svg_plot.cpp LIBS nanoloop_tool)
nanoloop_add_test(daemon_test_design_cli SOURCES test_design_cli.cpp LIBS nlohmann_json::nlohmann_json)
target_compile_definitions(daemon_test_design_cli PRIVATE NANOLOOP_BIN="$<TARGET_FILE:nanoloop>")
add_dependencies(daemon_test_design_cli nanoloop)
