# systemd units for nanoloopd, the account and device access they rely on, and example configs.
#
# The units name nanoloopd by its final path, so configure with the prefix it will be installed
# under (a Debian package: -DCMAKE_INSTALL_PREFIX=/usr -DCMAKE_INSTALL_SYSCONFDIR=/etc).
# `cmake --install --prefix` moves the files but cannot rewrite ExecStart= inside them.
include(GNUInstallDirs)

# Relative paths are below the install prefix; systemd, systemd-sysusers and udev all search
# /usr/local/lib/... as well as /usr/lib/..., so the default prefix works too.
set(NANOLOOP_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING
  "Where the systemd units are installed (relative: below CMAKE_INSTALL_PREFIX)")
set(NANOLOOP_SYSUSERS_DIR "lib/sysusers.d" CACHE STRING
  "Where nanoloop.conf for systemd-sysusers is installed (relative: below CMAKE_INSTALL_PREFIX)")
set(NANOLOOP_UDEV_RULES_DIR "lib/udev/rules.d" CACHE STRING
  "Where the udev rule for the RT devices is installed (relative: below CMAKE_INSTALL_PREFIX)")

set(NANOLOOPD_EXECUTABLE "${CMAKE_INSTALL_FULL_BINDIR}/nanoloopd")
# One template, two units: nanoloopd.service (one setup, /etc/nanoloop/nanoloopd.yaml) and the
# instance template nanoloopd@.service (nanoloopd@NAME: /etc/nanoloop/NAME.yaml). Only these
# lines differ between them; every other setting is written once.
set(generated_units "")
foreach(unit IN ITEMS nanoloopd.service nanoloopd@.service)
  if(unit STREQUAL "nanoloopd.service")
    set(NANOLOOP_UNIT_HEADER "# nanoloopd: nanoloop's real-time feedback loop (one SCHED_FIFO thread at 30-50 kHz).
# Several setups on one PC: use the instance template nanoloopd@.service instead.")
    set(NANOLOOP_UNIT_NAME "nanoloopd.service")
    set(NANOLOOP_UNIT_DESCRIPTION "")
    set(NANOLOOP_UNIT_CONFIG "nanoloopd")
    set(NANOLOOP_UNIT_STATE "nanoloop")
    set(NANOLOOP_UNIT_RUNTIME "nanoloop")
  else()
    set(NANOLOOP_UNIT_HEADER "# nanoloopd@NAME: one nanoloop setup of several on this PC, configured by /etc/nanoloop/NAME.yaml
# (systemctl enable --now nanoloopd@NAME). Each config must pin its loop to its own CPU.")
    set(NANOLOOP_UNIT_NAME "nanoloopd@NAME.service")
    set(NANOLOOP_UNIT_DESCRIPTION " (%i)")
    set(NANOLOOP_UNIT_CONFIG "%i")
    set(NANOLOOP_UNIT_STATE "nanoloop/%i")
    set(NANOLOOP_UNIT_RUNTIME "nanoloop-%i")
  endif()
  configure_file(nanoloopd.service.in ${CMAKE_CURRENT_BINARY_DIR}/${unit} @ONLY)
  list(APPEND generated_units ${CMAKE_CURRENT_BINARY_DIR}/${unit})
endforeach()
# For tests/integration/systemd, which verifies the generated units.
set_property(GLOBAL PROPERTY NANOLOOP_SYSTEMD_UNITS "${generated_units}")
set_property(GLOBAL PROPERTY NANOLOOP_SYSUSERS_FILE
  "${CMAKE_CURRENT_SOURCE_DIR}/nanoloop.sysusers.conf")

install(FILES ${generated_units} DESTINATION ${NANOLOOP_SYSTEMD_UNIT_DIR})
install(FILES nanoloop.sysusers.conf DESTINATION ${NANOLOOP_SYSUSERS_DIR} RENAME nanoloop.conf)
install(FILES 60-nanoloop.rules DESTINATION ${NANOLOOP_UDEV_RULES_DIR})

# Examples only: an install must not overwrite a lab's edited /etc/nanoloop/nanoloopd.yaml.
install(FILES ${PROJECT_SOURCE_DIR}/config/fsm-pid-alpha.yaml
  DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/nanoloop RENAME nanoloopd.yaml.example)
install(FILES cyclonedds.xml.example dds-security.yaml.example DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/nanoloop)
# A directory install matches at install time, so configs added to config/ later are included
# without re-running CMake.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/config/
  DESTINATION ${CMAKE_INSTALL_DATADIR}/nanoloop/examples
  FILES_MATCHING PATTERN "*.yaml")
