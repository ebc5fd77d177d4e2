# The gateway's frame encoder and input handling, without a server or a daemon.
nanoloop_add_test(gateway_test_frame_and_input SOURCES test_frame_and_input.cpp LIBS nanoloop::gateway)
