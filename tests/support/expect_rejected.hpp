#pragma once
// A call that must throw std::invalid_argument whose message names every needle (the field, the
// value, what is allowed).

#include <gtest/gtest.h>

#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace nanoloop::test {

inline void expect_rejected(const std::function<void()>& f,
                            const std::vector<std::string>& needles) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one mentioning " << needles.front();
  } catch (const std::invalid_argument& e) {
    for (const std::string& n : needles)
      EXPECT_NE(std::string(e.what()).find(n), std::string::npos)
          << "message \"" << e.what() << "\" lacks \"" << n << "\"";
  }
}

}  // namespace nanoloop::test
