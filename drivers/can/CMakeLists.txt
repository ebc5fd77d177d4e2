# SocketCAN backend (issue 6): CAN_RAW frames <-> channels, CANopen-style SYNC/PDO/heartbeat/EMCY.
# Linux headers only (linux/can.h); no library beyond the C library. See README.md.
add_library(nanoloop_drivers_can STATIC
  src/config.cpp
  src/frame_codec.cpp
  src/socket_seam.cpp
  src/socketcan_backend.cpp
)
target_include_directories(nanoloop_drivers_can PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/../include)
target_link_libraries(nanoloop_drivers_can PUBLIC nanoloop::hal PRIVATE nanoloop_warnings)
add_library(nanoloop::drivers_can ALIAS nanoloop_drivers_can)
