# SocketCAN backend (issue 6): field rules, options, the backend through its socketpair seam, the
# RT allocation promise, the opt-in vcan test, and closed loop with LoopCore.
nanoloop_add_test(can_test_field SOURCES test_field.cpp LIBS nanoloop::drivers_can nanoloop::hal_sim)
nanoloop_add_test(can_test_config SOURCES test_config.cpp LIBS nanoloop::drivers_can nanoloop::hal_sim)
nanoloop_add_test(can_test_socketcan_backend SOURCES test_socketcan_backend.cpp
  LIBS nanoloop::drivers_can nanoloop::hal_sim)
nanoloop_add_test(can_test_end_to_end SOURCES test_end_to_end.cpp
  LIBS nanoloop::drivers_can nanoloop::hal_sim nanoloop::tools)
target_compile_definitions(can_test_end_to_end PRIVATE
  NANOLOOP_CAN_README="${PROJECT_SOURCE_DIR}/drivers/can/README.md")
# The RT promise counts heap use (operator new and malloc) with the shared counter.
nanoloop_add_test(can_test_rt_allocation SOURCES test_rt_allocation.cpp
  LIBS nanoloop::drivers_can nanoloop::hal_sim nanoloop::alloc_counter)
# Opt-in: the kernel's CAN_RAW on a vcan interface; skips, saying why, where there is none.
nanoloop_add_test(can_test_vcan SOURCES test_vcan.cpp LIBS nanoloop::drivers_can nanoloop::hal_sim)
# nanoloop's heartbeat and the drives' consumer time by SDO; a loop process killed -9 (fork), the
# simulated drive on the other end of the socketpair disables within its consumer time.
nanoloop_add_test(can_test_heartbeat SOURCES test_heartbeat.cpp
  LIBS nanoloop::drivers_can nanoloop::hal_sim nanoloop::tools)
