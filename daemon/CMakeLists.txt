# nanoloop (client and engineer's tool). nanoloopd comes with the daemon issue.
add_library(nanoloop_tool STATIC
  src/svg_plot.cpp
  src/design_command.cpp
)
target_include_directories(nanoloop_tool PUBLIC include)
target_link_libraries(nanoloop_tool PUBLIC nanoloop::controllers nlohmann_json::nlohmann_json fmt::fmt
  CLI11::CLI11 PRIVATE nanoloop_warnings)

add_executable(nanoloop src/nanoloop_main.cpp)
target_link_libraries(nanoloop PRIVATE nanoloop_tool nanoloop_warnings)
install(TARGETS nanoloop RUNTIME DESTINATION bin)
