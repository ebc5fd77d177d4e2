#pragma once
// Text made safe inside XML character data and attribute values: the one escape for every XML
// nanoloop writes (the Cyclone <Security> fragment, governance and permissions documents, the
// SVG plots of daemon/tools). Lives here, the lowest library that writes XML.

#include <string>

namespace nanoloop::daemon::security {

/// Escapes & < > " ' for element content and attribute values; drops the control characters
/// XML 1.0 forbids (all below 0x20 but tab, newline and carriage return).
[[nodiscard]] inline std::string xml_escape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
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
      case '\'':
        out += "&apos;";
        break;
      default: {
        const auto u = static_cast<unsigned char>(c);
        if (u < 0x20U && c != '\t' && c != '\n' && c != '\r') break;
        out += c;
      }
    }
  }
  return out;
}

}  // namespace nanoloop::daemon::security
