# DDS Security: the lab CA tool (`nanoloop security init/add`, lab_ca.hpp) and the checks and
# Cyclone XML of a participant's security files (files.hpp), used by the daemon's config loader
# and the client. OpenSSL from Debian: libcrypto for the checks, the openssl program to make
# keys, certificates and signed documents. Knows no DDS and no YAML.
find_package(OpenSSL REQUIRED)
add_library(nanoloop_security STATIC src/files.cpp src/lab_ca.cpp src/network.cpp)
target_include_directories(nanoloop_security PUBLIC include)
target_link_libraries(nanoloop_security PUBLIC fmt::fmt PRIVATE OpenSSL::Crypto nanoloop_warnings)
add_library(nanoloop::security ALIAS nanoloop_security)
