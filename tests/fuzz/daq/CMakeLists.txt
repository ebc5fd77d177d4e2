# Fuzzing the comedi backend's configuration: arbitrary key = value text -> hal::Options ->
# comedi_config_from_options -> open() on the scripted PCI-6221 -> a few cycles.
#
# The corpus replay builds with any compiler and runs in the normal test suite; the libFuzzer
# target needs clang and NANOLOOP_FUZZ=ON (tests/fuzz/run_daq_fuzz.sh configures its own build
# directory that way and runs it for a bounded time).
if(NOT DEFINED NANOLOOP_FUZZ)
  option(NANOLOOP_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
endif()

set(daq_fuzz_includes ${CMAKE_CURRENT_SOURCE_DIR}/../../unit/drivers/daq)

add_executable(daq_fuzz_options_replay fuzz_daq_options.cpp replay_corpus.cpp)
target_include_directories(daq_fuzz_options_replay PRIVATE ${daq_fuzz_includes})
target_link_libraries(daq_fuzz_options_replay PRIVATE nanoloop::drivers_daq nanoloop_warnings)
add_test(NAME daq_fuzz_options_corpus
  COMMAND daq_fuzz_options_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus)

if(NANOLOOP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "NANOLOOP_FUZZ needs clang for libFuzzer (configure with "
                        "-DCMAKE_CXX_COMPILER=clang++, or run tests/fuzz/run_daq_fuzz.sh)")
  endif()
  add_executable(fuzz_daq_options fuzz_daq_options.cpp)
  target_include_directories(fuzz_daq_options PRIVATE ${daq_fuzz_includes})
  target_compile_options(fuzz_daq_options PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_daq_options PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_daq_options PRIVATE nanoloop::drivers_daq nanoloop_warnings)
endif()
