# The comedi DAQ backend (drivers/daq), through the scripted comedilib table in fake_comedi.hpp,
# plus the opt-in run on the kernel's comedi_test driver (skipped, with its reason, without it).
set(daq_tests
  test_comedi_options.cpp
  test_comedi_open.cpp
  test_comedi_cycle.cpp
  test_comedi_test_driver.cpp
  test_comedi_watchdog.cpp
)
foreach(src ${daq_tests})
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "^test_" "" thing ${name})
  nanoloop_add_test(daq_test_${thing} SOURCES ${src} LIBS nanoloop::drivers_daq nanoloop::hal_sim)
endforeach()
# Its own program: the allocation counter replaces the allocator of every program that links it.
nanoloop_add_test(daq_test_comedi_allocation SOURCES test_comedi_allocation.cpp
  LIBS nanoloop::drivers_daq nanoloop::hal_sim nanoloop::alloc_counter)
