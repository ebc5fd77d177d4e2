# comedilib DAQ backend ("comedi", issue 6): Debian's libcomedi-dev, found through its
# comedilib.pc, or by name where pkg-config does not know it.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(COMEDILIB QUIET IMPORTED_TARGET comedilib)
endif()
if(TARGET PkgConfig::COMEDILIB)
  set(nanoloop_comedilib PkgConfig::COMEDILIB)
else()
  find_path(COMEDILIB_INCLUDE_DIR comedilib.h)
  find_library(COMEDILIB_LIBRARY comedi)
  if(NOT COMEDILIB_INCLUDE_DIR OR NOT COMEDILIB_LIBRARY)
    message(FATAL_ERROR "comedilib not found: install libcomedi-dev (scripts/deps.sh)")
  endif()
  add_library(nanoloop_comedilib_found INTERFACE)
  target_include_directories(nanoloop_comedilib_found SYSTEM INTERFACE ${COMEDILIB_INCLUDE_DIR})
  target_link_libraries(nanoloop_comedilib_found INTERFACE ${COMEDILIB_LIBRARY} m)
  set(nanoloop_comedilib nanoloop_comedilib_found)
endif()

add_library(nanoloop_drivers_daq STATIC
  src/comedi_config.cpp
  src/comedi_backend.cpp
)
target_include_directories(nanoloop_drivers_daq PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/../include)
# PUBLIC: the call table in comedi_calls.hpp is written in comedilib's types.
target_link_libraries(nanoloop_drivers_daq PUBLIC nanoloop::hal ${nanoloop_comedilib}
  PRIVATE nanoloop_warnings)
add_library(nanoloop::drivers_daq ALIAS nanoloop_drivers_daq)
