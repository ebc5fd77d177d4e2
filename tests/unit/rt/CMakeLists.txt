# The RT infrastructure: rings, seqlock, histograms, timer policy, thread setup, RT promise.
nanoloop_add_test(rt_test_spsc_ring SOURCES test_spsc_ring.cpp LIBS nanoloop::rt)
nanoloop_add_test(rt_test_latest_value SOURCES test_latest_value.cpp LIBS nanoloop::rt)
nanoloop_add_test(rt_test_histogram SOURCES test_histogram.cpp LIBS nanoloop::rt)
nanoloop_add_test(rt_test_periodic_timer SOURCES test_periodic_timer.cpp LIBS nanoloop::rt)
nanoloop_add_test(rt_test_thread_setup SOURCES test_thread_setup.cpp LIBS nanoloop::rt SERIAL)
nanoloop_add_test(rt_test_alloc_guard SOURCES test_alloc_guard.cpp
  LIBS nanoloop::rt nanoloop::alloc_counter SERIAL)
