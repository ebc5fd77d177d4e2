cmake_minimum_required(VERSION 3.25)
project(nanoloop VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 probes its library with a C compile

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

include(GNUInstallDirs)

option(NANOLOOP_WERROR "Treat warnings as errors (on in CI)" OFF)
option(NANOLOOP_BUILD_TESTS "Build the tests" ON)
option(NANOLOOP_BUILD_BENCH "Build the Google Benchmark programs" ON)

# Warnings for our own targets only (third-party headers are included as SYSTEM).
add_library(nanoloop_warnings INTERFACE)
target_compile_options(nanoloop_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion -Wnon-virtual-dtor
  $<$<BOOL:${NANOLOOP_WERROR}>:-Werror>)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)

add_subdirectory(controllers)
add_subdirectory(hal)
add_subdirectory(drivers)
add_subdirectory(daemon)
add_subdirectory(systemd)

if(NANOLOOP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
