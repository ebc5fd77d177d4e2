#pragma once
// Runs a shell command line for the tests that drive the executables (nanoloop, nanoloopd,
// nanoloop security): its exit code, standard output and standard error.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>

namespace nanoloop::test {

struct CommandResult {
  int code = -1;    ///< the exit status; -1 when the command did not exit (a signal) or not run
  std::string out;  ///< standard output (with standard error after it for kMerged)
  std::string err;  ///< standard error (kSeparate)
  /// Both streams, labelled: what a failed assertion prints.
  [[nodiscard]] std::string all() const { return "stdout:\n" + out + "\nstderr:\n" + err; }
};

enum class Stderr {
  kSeparate,  ///< into CommandResult::err
  kMerged,    ///< into CommandResult::out, as a terminal shows it (2>&1)
  kDiscard,   ///< to /dev/null
};

/// Runs `cmd` through /bin/sh. Standard error goes where `e` says; kSeparate writes it to a
/// temporary file of this process (its pid and a counter: tests of one binary run in parallel).
inline CommandResult run_command(const std::string& cmd, Stderr e = Stderr::kSeparate) {
  static int calls = 0;
  const std::string err_file = ::testing::TempDir() + "nanoloop_stderr_" +
                               std::to_string(getpid()) + "_" + std::to_string(++calls);
  const std::string redirect = e == Stderr::kMerged    ? " 2>&1"
                               : e == Stderr::kDiscard ? " 2>/dev/null"
                                                       : " 2>" + err_file;
  CommandResult r;
  FILE* p = popen((cmd + redirect).c_str(), "r");
  if (p == nullptr) return r;
  std::array<char, 4096> buf{};
  std::size_t got = 0;
  while ((got = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), got);
  const int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  if (e == Stderr::kSeparate) {
    std::ifstream f(err_file);
    r.err.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
    unlink(err_file.c_str());
  }
  return r;
}

}  // namespace nanoloop::test
