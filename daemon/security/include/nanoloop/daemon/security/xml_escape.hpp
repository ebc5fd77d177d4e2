#pragma once
// Private to nanoloop::security: text made safe inside XML character data and attribute values
// (the Cyclone <Security> fragment, governance and permissions documents).

#include <string>

namespace nanoloop::daemon::security::detail {

[[nodiscard]] inline std::string xml_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

}  // namespace nanoloop::daemon::security::detail
