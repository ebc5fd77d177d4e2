# Benchmarks: they report, they do not pass or fail on time (DESIGN.md, Testing).
find_package(benchmark REQUIRED)

# RuntimeController::step() at the 50 kHz coefficient sets of the papers' designs.
add_executable(bench_controllers bench_controllers.cpp)
target_link_libraries(bench_controllers PRIVATE nanoloop::controllers benchmark::benchmark
  nanoloop_warnings)
