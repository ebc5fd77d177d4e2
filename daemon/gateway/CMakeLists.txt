# `nanoloop serve`: the HTTP/WebSocket gateway (README "Dashboard and HTTP API"). A DDS client
# like the other verbs: it may include the DDS API and the client's Session, never the daemon's
# bridge or RT loop. Boost.Beast/Asio are header-only (Debian libboost-dev).
find_package(Boost 1.74 REQUIRED)
find_package(Threads REQUIRED)

add_library(nanoloop_gateway STATIC
  src/frame.cpp
  src/http_util.cpp
  src/gateway.cpp
  src/controller_view.cpp
  src/recordings.cpp
  src/serve_command.cpp
)
target_include_directories(nanoloop_gateway PUBLIC include)
target_link_libraries(nanoloop_gateway PUBLIC nanoloop::client PRIVATE Boost::headers Threads::Threads nanoloop_version nanoloop_warnings)
# The page's files: the source tree's www/ (the installed share dir when installed).
target_compile_definitions(nanoloop_gateway PRIVATE
  NANOLOOP_WWW_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/www"
  NANOLOOP_WWW_INSTALL_DIR="${CMAKE_INSTALL_FULL_DATADIR}/nanoloop/www"
  NANOLOOP_DYGRAPHS_DIR="/usr/share/javascript/dygraphs")
add_library(nanoloop::gateway ALIAS nanoloop_gateway)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/www)
  install(DIRECTORY www/ DESTINATION ${CMAKE_INSTALL_DATADIR}/nanoloop/www)
endif()
