#pragma once
// The gateway's input handling, apart from the server so that it is tested alone: request
// targets, query strings, request bodies (bounded JSON), what is echoed back, tokens.

#include <cstddef>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace nanoloop::daemon::gateway {

/// A request the gateway refuses: the HTTP status and the message (naming field, value, allowed).
class HttpError : public std::runtime_error {
 public:
  HttpError(unsigned status, const std::string& message)
      : std::runtime_error(message), status_(status) {}
  [[nodiscard]] unsigned status() const noexcept { return status_; }

 private:
  unsigned status_;
};

inline constexpr std::size_t kMaxBodyBytes = 128 * 1024;
inline constexpr std::size_t kMaxHeaderBytes = 8 * 1024;
inline constexpr int kMaxJsonDepth = 8;
inline constexpr std::size_t kMaxEchoChars = 64;

/// s as it may be echoed in a message: printable ASCII only (others as '?'), at most
/// kMaxEchoChars (then "...").
[[nodiscard]] std::string shown(std::string_view s);

/// %XX and '+' decoded; a malformed escape is kept as typed.
[[nodiscard]] std::string percent_decode(std::string_view s);

struct Target {
  std::vector<std::string> segments;  ///< the path split at '/', decoded, empty ones dropped
  std::map<std::string, std::string> query;
};
[[nodiscard]] Target parse_target(std::string_view target);

/// The body as a JSON object: at most kMaxBodyBytes (413), nested at most kMaxJsonDepth (400),
/// an object (400), keys among `allowed` (400 naming the key and the allowed ones). An empty
/// body is {}.
[[nodiscard]] nlohmann::json parse_body(std::string_view body,
                                        const std::vector<std::string>& allowed);

/// body[key] as a number (nullopt when absent; HttpError 400 naming key, value and the type).
[[nodiscard]] std::optional<double> number_field(const nlohmann::json& body, const char* key);
[[nodiscard]] std::optional<std::string> string_field(const nlohmann::json& body, const char* key);
[[nodiscard]] std::optional<bool> bool_field(const nlohmann::json& body, const char* key);

/// A static file's name: [A-Za-z0-9._-]+, not starting with '.'.
[[nodiscard]] bool safe_file_name(std::string_view name) noexcept;

/// Equal in time independent of where they differ (a token).
[[nodiscard]] bool same_secret(std::string_view a, std::string_view b) noexcept;

/// The token in a file: its content without surrounding white space; throws std::runtime_error
/// naming the file when it cannot be read, is empty or is readable by others (mode & 077).
[[nodiscard]] std::string read_token_file(const std::string& path);

struct ListenAddress {
  std::string host;
  unsigned short port = 0;
};
/// "HOST:PORT" or "[V6]:PORT"; throws std::invalid_argument naming the value and the form.
[[nodiscard]] ListenAddress parse_listen(const std::string& text);

/// The JSON error body {"error": message}.
[[nodiscard]] std::string error_body(const std::string& message);
/// j.dump() that replaces invalid UTF-8 instead of throwing.
[[nodiscard]] std::string dump(const nlohmann::json& j);

}  // namespace nanoloop::daemon::gateway
