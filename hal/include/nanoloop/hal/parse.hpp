#pragma once
// One grammar for the values every text reader takes: the YAML config (yaml_reader), backend
// options (options.cpp), --run scripts, trajectory specs, tune and set-limits args, the client's
// set-point and the design command's lists. Header-only, no dependencies, no allocation but
// split()'s vector: the RT path may include it.
//
//   number  a decimal as std::from_chars reads it, with an optional sign: "2.5", "+1e-4", "-3",
//           ".5"; nothing around it (a reader whose grammar allows blanks trims first); not
//           "nan", "inf", hex, units or "+-1"
//   bool    true or false (not yes/no, on/off, 1/0: YAML 1.2's core schema, and what the
//           config file has always taken)
//   list    items separated by one delimiter character, each trimmed of blanks
//   duration  a number of seconds (no unit suffix)

#include <charconv>
#include <cmath>
#include <optional>
#include <string_view>
#include <system_error>
#include <vector>

namespace nanoloop::hal {

enum class NumberStatus {
  kOk,
  kMalformed,   ///< not a decimal number at all
  kNotFinite,   ///< "nan", "inf", "infinity" (any case, signed)
  kOutOfRange,  ///< a decimal beyond a double's range ("1e999", "1e-999")
};

struct ParsedNumber {
  NumberStatus status = NumberStatus::kMalformed;
  double value = 0.0;  ///< the number (kOk), NaN or +-Inf (kNotFinite)
};

/// The number grammar above.
[[nodiscard]] inline ParsedNumber parse_decimal(std::string_view text) noexcept {
  std::string_view t = text;
  // from_chars takes a '-' but no '+'; "+-1" stays refused.
  if (t.size() > 1 && t.front() == '+' && t[1] != '-' && t[1] != '+') t.remove_prefix(1);
  double v = 0.0;
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || end != t.data() + t.size()) return {NumberStatus::kMalformed, 0.0};
  if (ec == std::errc::result_out_of_range) return {NumberStatus::kOutOfRange, 0.0};
  if (ec != std::errc()) return {NumberStatus::kMalformed, 0.0};
  if (!std::isfinite(v)) return {NumberStatus::kNotFinite, v};
  return {NumberStatus::kOk, v};
}

/// A finite number, or nullopt.
[[nodiscard]] inline std::optional<double> parse_finite(std::string_view text) noexcept {
  const ParsedNumber n = parse_decimal(text);
  if (n.status != NumberStatus::kOk) return std::nullopt;
  return n.value;
}

/// true or false, or nullopt.
[[nodiscard]] inline std::optional<bool> parse_bool(std::string_view text) noexcept {
  if (text == "true") return true;
  if (text == "false") return false;
  return std::nullopt;
}

/// text without leading and trailing spaces and tabs.
[[nodiscard]] inline std::string_view trim(std::string_view s) noexcept {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

/// The items of a list, each trimmed ("a, b" -> {"a", "b"}; "" -> {""}; "a," -> {"a", ""}).
[[nodiscard]] inline std::vector<std::string_view> split(std::string_view list, char delimiter) {
  std::vector<std::string_view> out;
  for (;;) {
    const auto at = list.find(delimiter);
    out.push_back(trim(list.substr(0, at)));
    if (at == std::string_view::npos) break;
    list.remove_prefix(at + 1);
  }
  return out;
}

}  // namespace nanoloop::hal
