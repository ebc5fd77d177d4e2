#include "nanoloop/daemon/gateway/http_util.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/stat.h>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <sstream>

namespace nanoloop::daemon::gateway {

using nlohmann::json;

std::string shown(std::string_view s) {
  std::string out;
  for (const char c : s.substr(0, kMaxEchoChars)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (s.size() > kMaxEchoChars) out += "...";
  return out;
}

namespace {
int hex(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}
}  // namespace

std::string percent_decode(std::string_view s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out += ' ';
    } else if (s[i] == '%' && i + 2 < s.size() && hex(s[i + 1]) >= 0 && hex(s[i + 2]) >= 0) {
      out += static_cast<char>(hex(s[i + 1]) * 16 + hex(s[i + 2]));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

Target parse_target(std::string_view target) {
  Target t;
  const auto q = target.find('?');
  const std::string_view path = target.substr(0, q);
  std::size_t i = 0;
  while (i <= path.size()) {
    const auto j = std::min(path.find('/', i), path.size());
    if (j > i) t.segments.push_back(percent_decode(path.substr(i, j - i)));
    i = j + 1;
  }
  if (q != std::string_view::npos) {
    std::string_view rest = target.substr(q + 1);
    while (!rest.empty()) {
      const auto amp = rest.find('&');
      const std::string_view kv = rest.substr(0, amp);
      const auto eq = kv.find('=');
      if (!kv.empty())
        t.query[percent_decode(kv.substr(0, eq))] =
            eq == std::string_view::npos ? std::string() : percent_decode(kv.substr(eq + 1));
      if (amp == std::string_view::npos) break;
      rest = rest.substr(amp + 1);
    }
  }
  return t;
}

json parse_body(std::string_view body, const std::vector<std::string>& allowed) {
  if (body.size() > kMaxBodyBytes)
    throw HttpError(413,
                    fmt::format("body: {} bytes, allowed at most {}", body.size(), kMaxBodyBytes));
  if (body.find_first_not_of(" \t\r\n") == std::string_view::npos) return json::object();
  json j;
  try {
    j = json::parse(body, [](int depth, json::parse_event_t, json&) {
      if (depth >= kMaxJsonDepth)  // depth counts from 0: the kMaxJsonDepth-th container is at
                                   // kMaxJsonDepth - 1
        throw HttpError(400, fmt::format("body: JSON nested deeper than {} levels", kMaxJsonDepth));
      return true;
    });
  } catch (const json::parse_error& e) {
    throw HttpError(400,
                    fmt::format("body: not JSON ({}); allowed: an object such as {{}}", e.what()));
  }
  if (!j.is_object())
    throw HttpError(400, fmt::format("body: a JSON {}, allowed: an object", j.type_name()));
  for (const auto& [k, v] : j.items())
    if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
      throw HttpError(400,
                      fmt::format("body: unknown field '{}'; allowed: {}", shown(k),
                                  allowed.empty() ? std::string("none")
                                                  : fmt::format("{}", fmt::join(allowed, ", "))));
  return j;
}

std::optional<double> number_field(const json& body, const char* key) {
  if (!body.contains(key) || body[key].is_null()) return std::nullopt;
  if (!body[key].is_number())
    throw HttpError(400, fmt::format("{}: {} is not allowed (a number, SI units)", key,
                                     shown(body[key].dump())));
  return body[key].get<double>();
}

std::optional<std::string> string_field(const json& body, const char* key) {
  if (!body.contains(key) || body[key].is_null()) return std::nullopt;
  if (!body[key].is_string())
    throw HttpError(400,
                    fmt::format("{}: {} is not allowed (a string)", key, shown(body[key].dump())));
  return body[key].get<std::string>();
}

std::optional<bool> bool_field(const json& body, const char* key) {
  if (!body.contains(key) || body[key].is_null()) return std::nullopt;
  if (!body[key].is_boolean())
    throw HttpError(
        400, fmt::format("{}: {} is not allowed (true or false)", key, shown(body[key].dump())));
  return body[key].get<bool>();
}

bool safe_file_name(std::string_view name) noexcept {
  if (name.empty() || name.front() == '.') return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' ||
           c == '_' || c == '-';
  });
}

bool same_secret(std::string_view a, std::string_view b) noexcept {
  unsigned diff = a.size() == b.size() ? 0U : 1U;
  const std::size_t n = std::max(a.size(), b.size());
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = static_cast<unsigned char>(i < a.size() ? a[i] : 0);
    const auto y = static_cast<unsigned char>(i < b.size() ? b[i] : 0);
    diff |= static_cast<unsigned>(x ^ y);
  }
  return diff == 0;
}

std::string read_token_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(fmt::format("--token-file {}: cannot read it", path));
  struct stat st {};
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & 077) != 0)
    throw std::runtime_error(fmt::format(
        "--token-file {}: readable by others (mode {:o}); allowed: owner only (chmod 600)", path,
        st.st_mode & 0777));
  std::stringstream ss;
  ss << f.rdbuf();
  std::string t = ss.str();
  const auto b = t.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) throw std::runtime_error(fmt::format("--token-file {}: empty", path));
  t = t.substr(b, t.find_last_not_of(" \t\r\n") - b + 1);
  if (t.size() < 16)
    throw std::runtime_error(
        fmt::format("--token-file {}: {} characters, allowed: at least 16", path, t.size()));
  return t;
}

ListenAddress parse_listen(const std::string& text) {
  const auto colon = text.rfind(':');
  const auto bad = [&] {
    return std::invalid_argument(
        fmt::format("--listen '{}': allowed: HOST:PORT (127.0.0.1:8080, [::1]:8080, 0.0.0.0:8080; "
                    "port 0: any free)",
                    shown(text)));
  };
  if (colon == std::string::npos || colon == 0) throw bad();
  ListenAddress a;
  a.host = text.substr(0, colon);
  if (a.host.size() > 2 && a.host.front() == '[' && a.host.back() == ']')
    a.host = a.host.substr(1, a.host.size() - 2);
  const std::string port = text.substr(colon + 1);
  unsigned v = 0;
  const auto [p, ec] = std::from_chars(port.data(), port.data() + port.size(), v);
  if (ec != std::errc() || p != port.data() + port.size() || port.empty() || v > 65535) throw bad();
  a.port = static_cast<unsigned short>(v);
  return a;
}

std::string dump(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

std::string error_body(const std::string& message) { return dump(json{{"error", message}}); }

}  // namespace nanoloop::daemon::gateway
