// The design-time side of trajectories: the grammar as data, the validated factories and the
// SPEC parser. They throw std::invalid_argument; nothing here runs on the RT thread (the RT side,
// sample() and friends, is trajectory.cpp).
#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <system_error>
#include <vector>

#include "nanoloop/daemon/trajectory.hpp"
#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon {
namespace {

// --- the grammar as data: the factories and the parser check against the same table --------

enum class Rule : std::uint8_t { kNonzero, kPositive };

struct KeySpec {
  std::string_view key;
  Rule rule;
  std::string_view meaning;  // for messages: what the key is, with its unit
};

struct KindSpec {
  TrajectoryKind kind;
  std::string_view name;
  std::array<KeySpec, 2> keys;
  std::size_t key_count;
};

constexpr std::array<KindSpec, 6> kKinds{{
    {TrajectoryKind::kStep,
     "step",
     {{{"amplitude", Rule::kNonzero, "step size in SI units; the sign gives the direction"}, {}}},
     1},
    {TrajectoryKind::kSmoothStep,
     "smooth-step",
     {{{"amplitude", Rule::kNonzero, "move size in SI units; the sign gives the direction"},
       {"time", Rule::kPositive, "duration of the move in s"}}},
     2},
    {TrajectoryKind::kRamp,
     "ramp",
     {{{"velocity", Rule::kPositive, "speed in SI units per s; the direction is distance's sign"},
       {"distance", Rule::kNonzero, "move length in SI units; the sign gives the direction"}}},
     2},
    {TrajectoryKind::kTriangle,
     "triangle",
     {{{"amplitude", Rule::kPositive, "half the peak-to-peak excursion in SI units"},
       {"freq", Rule::kPositive, "fundamental frequency in Hz"}}},
     2},
    {TrajectoryKind::kSine,
     "sine",
     {{{"amplitude", Rule::kPositive, "half the peak-to-peak excursion in SI units"},
       {"freq", Rule::kPositive, "frequency in Hz"}}},
     2},
    {TrajectoryKind::kCircle,
     "circle",
     {{{"radius", Rule::kPositive, "circle radius in SI units"},
       {"freq", Rule::kPositive, "turns per second in Hz"}}},
     2},
}};

const KindSpec& kind_spec(TrajectoryKind kind) {
  for (const KindSpec& k : kKinds)
    if (k.kind == kind) return k;
  throw std::logic_error("trajectory: kind missing from the grammar table");
}

std::string kind_list() {
  std::string out;
  for (const KindSpec& k : kKinds) {
    if (!out.empty()) out += ", ";
    out += k.name;
  }
  return out;
}

std::string key_list(const KindSpec& k) {
  std::string out;
  for (std::size_t i = 0; i < k.key_count; ++i) {
    if (i > 0) out += ", ";
    out += k.keys[i].key;
  }
  return out;
}

std::string usage(const KindSpec& k) {
  std::string out = std::string(k.name) + ":";
  for (std::size_t i = 0; i < k.key_count; ++i) {
    if (i > 0) out += ",";
    out += fmt::format("{}=VALUE", k.keys[i].key);
  }
  return out;
}

// Why value breaks the rule, or nothing if it does not.
std::optional<std::string> violation(const KeySpec& key, double value) {
  if (!std::isfinite(value)) return fmt::format("must be a finite number (got {})", value);
  switch (key.rule) {
    case Rule::kNonzero:
      if (value == 0.0) return fmt::format("must be nonzero ({})", key.meaning);
      break;
    case Rule::kPositive:
      if (!(value > 0.0)) return fmt::format("must be > 0 ({}), got {}", key.meaning, value);
      break;
  }
  return std::nullopt;
}

// The factories' check: "smooth-step: time must be > 0 (...), got -1".
void check(TrajectoryKind kind, std::size_t key_index, double value) {
  const KindSpec& k = kind_spec(kind);
  const KeySpec& key = k.keys[key_index];
  if (auto why = violation(key, value))
    throw std::invalid_argument(fmt::format("trajectory {}: {} {}", k.name, key.key, *why));
}

std::string_view trim(std::string_view s) {
  constexpr std::string_view kSpace = " \t\r\n";
  const auto first = s.find_first_not_of(kSpace);
  if (first == std::string_view::npos) return {};
  const auto last = s.find_last_not_of(kSpace);
  return s.substr(first, last - first + 1);
}

std::vector<std::string_view> split(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  for (;;) {
    const auto pos = s.find(sep);
    out.push_back(s.substr(0, pos));
    if (pos == std::string_view::npos) return out;
    s.remove_prefix(pos + 1);
  }
}

}  // namespace

std::string_view to_string(TrajectoryKind kind) noexcept {
  for (const KindSpec& k : kKinds)
    if (k.kind == kind) return k.name;
  return "?";
}

// --- factories ---------------------------------------------------------------------------

Trajectory Trajectory::step(double amplitude) {
  check(TrajectoryKind::kStep, 0, amplitude);
  Trajectory t;
  t.kind_ = TrajectoryKind::kStep;
  t.amplitude_ = amplitude;
  return t;
}

Trajectory Trajectory::smooth_step(double amplitude, double time_s) {
  check(TrajectoryKind::kSmoothStep, 0, amplitude);
  check(TrajectoryKind::kSmoothStep, 1, time_s);
  Trajectory t;
  t.kind_ = TrajectoryKind::kSmoothStep;
  t.amplitude_ = amplitude;
  t.time_s_ = time_s;
  return t;
}

Trajectory Trajectory::ramp(double velocity, double distance) {
  check(TrajectoryKind::kRamp, 0, velocity);
  check(TrajectoryKind::kRamp, 1, distance);
  Trajectory t;
  t.kind_ = TrajectoryKind::kRamp;
  t.velocity_ = velocity;
  t.distance_ = distance;
  return t;
}

Trajectory Trajectory::triangle(double amplitude, double freq_hz) {
  check(TrajectoryKind::kTriangle, 0, amplitude);
  check(TrajectoryKind::kTriangle, 1, freq_hz);
  Trajectory t;
  t.kind_ = TrajectoryKind::kTriangle;
  t.amplitude_ = amplitude;
  t.freq_hz_ = freq_hz;
  return t;
}

Trajectory Trajectory::sine(double amplitude, double freq_hz) {
  check(TrajectoryKind::kSine, 0, amplitude);
  check(TrajectoryKind::kSine, 1, freq_hz);
  Trajectory t;
  t.kind_ = TrajectoryKind::kSine;
  t.amplitude_ = amplitude;
  t.freq_hz_ = freq_hz;
  return t;
}

Trajectory Trajectory::circle(double radius, double freq_hz) {
  check(TrajectoryKind::kCircle, 0, radius);
  check(TrajectoryKind::kCircle, 1, freq_hz);
  Trajectory t;
  t.kind_ = TrajectoryKind::kCircle;
  t.amplitude_ = radius;
  t.freq_hz_ = freq_hz;
  return t;
}

// --- parser --------------------------------------------------------------------------------

std::string trajectory_grammar() {
  std::string out;
  for (const KindSpec& k : kKinds) {
    if (!out.empty()) out += "\n";
    out += usage(k);
  }
  return out;
}

namespace {
[[noreturn]] void fail_spec(const std::string& spec, const std::string& what) {
  throw std::invalid_argument(fmt::format("trajectory \"{}\": {}", spec, what));
}
}  // namespace

Trajectory parse_trajectory(const std::string& spec) {
  const auto fail = [&spec](const std::string& what) { fail_spec(spec, what); };

  const std::string_view whole = trim(spec);
  if (whole.empty())
    fail(fmt::format("empty; expected KIND:KEY=VALUE,... with KIND one of {}", kind_list()));

  const auto colon = whole.find(':');
  const std::string_view name = trim(whole.substr(0, colon));
  const KindSpec* kind = nullptr;
  for (const KindSpec& k : kKinds)
    if (k.name == name) kind = &k;
  if (kind == nullptr) {
    if (name.empty()) fail(fmt::format("no kind before ':'; kinds are {}", kind_list()));
    fail(fmt::format("unknown kind \"{}\"; kinds are {}", name, kind_list()));
  }

  std::array<std::optional<double>, 2> values{};
  const std::string_view params =
      colon == std::string_view::npos ? std::string_view{} : trim(whole.substr(colon + 1));
  if (!params.empty()) {
    for (const std::string_view raw : split(params, ',')) {
      const std::string_view item = trim(raw);
      if (item.empty()) fail(fmt::format("empty parameter in the list; write {}", usage(*kind)));
      const auto eq = item.find('=');
      const std::string_view key = trim(item.substr(0, eq));
      if (eq == std::string_view::npos)
        fail(fmt::format("parameter \"{}\" has no value; write {}=VALUE", item, key));
      if (key.empty()) fail(fmt::format("parameter \"{}\" has no key before '='", item));

      std::size_t index = kind->key_count;
      for (std::size_t i = 0; i < kind->key_count; ++i)
        if (kind->keys[i].key == key) index = i;
      if (index == kind->key_count)
        fail(fmt::format("unknown key \"{}\" for {}; its keys are {}", key, kind->name,
                         key_list(*kind)));
      if (values[index])
        fail(fmt::format("duplicate key \"{}\"; give each of {} once", key, key_list(*kind)));

      const std::string_view text = trim(item.substr(eq + 1));
      const hal::ParsedNumber parsed = hal::parse_decimal(text);
      if (parsed.status == hal::NumberStatus::kMalformed)
        fail(
            fmt::format("value \"{}\" of key \"{}\" is not a number; expected a decimal such "
                        "as 1e-5 ({})",
                        text, key, kind->keys[index].meaning));
      if (parsed.status == hal::NumberStatus::kOutOfRange)
        fail(fmt::format("value \"{}\" of key \"{}\" is out of the range of a double", text, key));
      const double value = parsed.value;  // finite, or nan/inf for violation() to name
      if (auto why = violation(kind->keys[index], value))
        fail(fmt::format("key \"{}\" {}", key, *why));
      values[index] = value;
    }
  }

  for (std::size_t i = 0; i < kind->key_count; ++i)
    if (!values[i])
      fail(fmt::format("missing key \"{}\" ({}); write {}", kind->keys[i].key,
                       kind->keys[i].meaning, usage(*kind)));

  const double a = *values[0];
  const double b = kind->key_count > 1 ? *values[1] : 0.0;
  switch (kind->kind) {
    case TrajectoryKind::kStep:
      return Trajectory::step(a);
    case TrajectoryKind::kSmoothStep:
      return Trajectory::smooth_step(a, b);
    case TrajectoryKind::kRamp:
      return Trajectory::ramp(a, b);
    case TrajectoryKind::kTriangle:
      return Trajectory::triangle(a, b);
    case TrajectoryKind::kSine:
      return Trajectory::sine(a, b);
    case TrajectoryKind::kCircle:
      return Trajectory::circle(a, b);
  }
  throw std::logic_error("trajectory: unhandled kind");
}

}  // namespace nanoloop::daemon
