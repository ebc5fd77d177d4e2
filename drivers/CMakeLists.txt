# Real I/O backends. Each registers itself with hal's BackendRegistry through
# nanoloop::drivers::add_driver_backends() (drivers/include/nanoloop/drivers/registry.hpp).
add_subdirectory(can)
add_subdirectory(daq)
