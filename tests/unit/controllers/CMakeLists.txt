set(controller_tests
  test_polynomial.cpp
  test_state_space.cpp
  test_pid_alpha.cpp
  test_pi2d.cpp
  test_damping_injection.cpp
  test_positive_feedback.cpp
  test_analysis.cpp
  test_discrete.cpp
  test_sampled_loop.cpp
  test_filters.cpp
)
foreach(src ${controller_tests})
  get_filename_component(name ${src} NAME_WE)
  nanoloop_add_test(controllers_${name} SOURCES ${src} LIBS nanoloop::controllers nanoloop_test_support)
endforeach()
# The RT promise (StepAndSwapNeverAllocate) counts heap use with the shared counter.
target_link_libraries(controllers_test_discrete PRIVATE nanoloop::alloc_counter)
