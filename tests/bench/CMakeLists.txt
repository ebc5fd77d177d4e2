# Benchmarks: they report, they do not pass or fail on time (README "Design": testing).
find_package(benchmark REQUIRED)

# RuntimeController::step() at the 50 kHz coefficient sets of the papers' designs.
add_executable(bench_controllers bench_controllers.cpp)
target_link_libraries(bench_controllers PRIVATE nanoloop::controllers benchmark::benchmark
  nanoloop_warnings)

# Wake-up latency of the real PeriodicTimer at 50 kHz, sleep and hybrid (a program, not Google
# Benchmark: it runs for seconds at SCHED_FIFO and prints a cyclictest-style summary).
add_executable(bench_rt_latency bench_rt_latency.cpp)
target_link_libraries(bench_rt_latency PRIVATE nanoloop::rt nanoloop_warnings)

# LoopCore::step() (sim backend read + write included) for 1, 2 and 8 FSM axes and the 2-axis
# piezo PI2D config: the execution time per cycle of nanoloopd's RT thread, without the wait.
add_executable(bench_loop_core bench_loop_core.cpp)
target_link_libraries(bench_loop_core PRIVATE nanoloop::tools benchmark::benchmark nanoloop_warnings)
target_compile_definitions(bench_loop_core PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")

# nanoloopd over DDS from a client on the same host: set-point latency (write to the cycle that
# applies it, and the Reply's round trip) and telemetry throughput; a program that needs a running
# daemon (tests/bench/dds_vs_ddsperf.sh starts one and puts ddsperf next to it).
add_executable(bench_dds bench_dds.cpp)
target_link_libraries(bench_dds PRIVATE nanoloop::client nanoloop_warnings)

# Identification maths: periodic estimation and the four-mode fit for 200 lines (the piezo stage
# of paper 002), the FSM fit, the multisine design, and one next() of each RT generator; per
# excitation kind, the seconds its plan plays and the whole analysis of a run (nanoloop::tools).
add_executable(bench_ident bench_ident.cpp)
target_link_libraries(bench_ident PRIVATE nanoloop::ident nanoloop::hal_sim nanoloop::tools nanoloop::alloc_counter nanoloop_test_support
  benchmark::benchmark nanoloop_warnings)

# A DISARM's Reply time while a flood of 64 KiB select-controllers arrives (in-process bridge on
# loopback DDS): the command path the design worker keeps free.
add_executable(bench_disarm_flood bench_disarm_flood.cpp)
target_link_libraries(bench_disarm_flood PRIVATE nanoloop::dds nanoloop::alloc_counter nanoloop_warnings)
target_compile_definitions(bench_disarm_flood PRIVATE NANOLOOP_CONFIG_DIR="${PROJECT_SOURCE_DIR}/config")
