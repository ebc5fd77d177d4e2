# Fuzzing the socketcan backend: the frame decoder/encoder (fuzz_can_decoder: any bytes a bus can
# deliver) and the option / frame-map parser (fuzz_can_options: any key = value text).
#
# The corpus replays build with any compiler and run in the normal test suite; the libFuzzer
# targets need clang and NANOLOOP_FUZZ=ON (tests/fuzz/run_can_fuzz.sh configures its own build
# directory that way and runs each for a bounded time).
if(NOT DEFINED NANOLOOP_FUZZ)
  option(NANOLOOP_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
endif()

foreach(target decoder options)
  add_executable(can_fuzz_${target}_replay fuzz_can_${target}.cpp replay_corpus.cpp)
  target_link_libraries(can_fuzz_${target}_replay PRIVATE nanoloop::drivers_can nanoloop_warnings)
  add_test(NAME can_fuzz_${target}_corpus
    COMMAND can_fuzz_${target}_replay ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target})
endforeach()

if(NANOLOOP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "NANOLOOP_FUZZ needs clang for libFuzzer (configure with "
                        "-DCMAKE_CXX_COMPILER=clang++, or run tests/fuzz/run_can_fuzz.sh)")
  endif()
  foreach(target decoder options)
    add_executable(fuzz_can_${target} fuzz_can_${target}.cpp)
    target_compile_options(fuzz_can_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(fuzz_can_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(fuzz_can_${target} PRIVATE nanoloop::drivers_can nanoloop_warnings)
  endforeach()
endif()
