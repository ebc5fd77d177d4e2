set(hal_tests
  test_frequency_response.cpp
  test_delayed_lti.cpp
  test_sensor.cpp
  test_faults.cpp
  test_rigid_link.cpp
  test_piezo_stage.cpp
  test_sim_backend.cpp
  test_allocation.cpp
  test_parse.cpp
)
foreach(src ${hal_tests})
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "^test_" "" thing ${name})
  nanoloop_add_test(hal_test_${thing} SOURCES ${src} LIBS nanoloop::hal_sim)
endforeach()
# The RT promise counts heap use (operator new and malloc) with the shared counter.
target_link_libraries(hal_test_allocation PRIVATE nanoloop::alloc_counter)
