#pragma once
// The design functions' refusal: a std::invalid_argument whose message is the parts streamed
// together, numbers with 10 significant digits (enough to name a value a user typed).

#include <sstream>
#include <stdexcept>

namespace nanoloop::controllers::detail {

template <typename... Parts>
[[noreturn]] void fail(const Parts&... parts) {
  std::ostringstream os;
  os.precision(10);
  (os << ... << parts);
  throw std::invalid_argument(os.str());
}

}  // namespace nanoloop::controllers::detail
