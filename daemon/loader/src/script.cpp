#include "nanoloop/daemon/script.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <charconv>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon {

namespace {

std::vector<std::string> words(const std::string& s) {
  std::vector<std::string> w;
  std::istringstream is(s);
  std::string x;
  while (is >> x) w.push_back(x);
  return w;
}

double number(const std::string& s, const std::string& what) {
  const std::optional<double> v = hal::parse_finite(s);
  if (!v) throw std::invalid_argument(fmt::format("{} '{}' is not a finite number", what, s));
  return *v;
}

std::size_t axis(const Config& c, const std::string& name) {
  if (const AxisConfig* a = c.find_axis(name)) return static_cast<std::size_t>(a - c.axes.data());
  std::vector<std::string_view> names;
  for (const AxisConfig& a : c.axes) names.emplace_back(a.name);
  throw std::invalid_argument(fmt::format("no axis '{}' (axes: {})", name, fmt::join(names, ", ")));
}

std::vector<std::size_t> axes_or_all(const Config& c, const std::vector<std::string>& w) {
  if (w.size() > 2) throw std::invalid_argument("takes one axis name or 'all'");
  std::vector<std::size_t> out;
  if (w.size() == 1 || w[1] == "all") {
    for (std::size_t i = 0; i < c.axes.size(); ++i) out.push_back(i);
  } else {
    out.push_back(axis(c, w[1]));
  }
  return out;
}

}  // namespace

std::vector<ScriptAction> parse_script(const std::string& text, const Config& config) {
  std::vector<ScriptAction> out;
  std::string cleaned;
  bool comment = false;
  for (char ch : text) {
    if (ch == '#') comment = true;
    if (ch == '\n') comment = false;
    if (!comment) cleaned += (ch == '\n' ? ';' : ch);
  }
  std::istringstream is(cleaned);
  std::string item;
  int n = 0;
  while (std::getline(is, item, ';')) {
    const std::vector<std::string> w = words(item);
    if (w.empty()) continue;
    ++n;
    ScriptAction a;
    a.text = item.substr(item.find_first_not_of(" \t"));
    try {
      const std::string& verb = w[0];
      if (verb == "arm" || verb == "disarm" || verb == "reset") {
        a.kind = verb == "arm"      ? ScriptAction::Kind::kArm
                 : verb == "disarm" ? ScriptAction::Kind::kDisarm
                                    : ScriptAction::Kind::kReset;
        a.axes = axes_or_all(config, w);
      } else if (verb == "setpoint") {
        if (w.size() != 3) throw std::invalid_argument("usage: setpoint AXIS VALUE");
        a.kind = ScriptAction::Kind::kSetpoint;
        a.axes = {axis(config, w[1])};
        a.value = number(w[2], "value");
        const AxisLimits& l = config.axes[a.axes[0]].limits;
        if (a.value < l.ref_min || a.value > l.ref_max)
          throw std::invalid_argument(
              fmt::format("value {} is outside axis {}'s limits.reference [{}, {}]", a.value,
                          config.axes[a.axes[0]].name, l.ref_min, l.ref_max));
      } else if (verb == "move") {
        if (w.size() != 3 && !(w.size() == 5 && w[3] == "for"))
          throw std::invalid_argument("usage: move AXIS[,AXIS2] SPEC [for SECONDS]");
        a.kind = ScriptAction::Kind::kMove;
        std::istringstream names(w[1]);
        std::string nm;
        while (std::getline(names, nm, ',')) a.axes.push_back(axis(config, nm));
        a.trajectory = parse_trajectory(w[2]);
        if (a.axes.size() != a.trajectory.axis_count())
          throw std::invalid_argument(fmt::format("the {} trajectory drives {} axis(es), {} given",
                                                  to_string(a.trajectory.kind()),
                                                  a.trajectory.axis_count(), a.axes.size()));
        if (w.size() == 5) {
          a.record_s = number(w[4], "duration");
          if (!(a.record_s > 0 && a.record_s <= 60))
            throw std::invalid_argument("the recording must be 0 .. 60 s long");
        } else if (a.trajectory.periodic()) {
          throw std::invalid_argument("a periodic trajectory needs 'for SECONDS'");
        } else {
          a.record_s = a.trajectory.duration_s() + 0.05;
        }
      } else if (verb == "wait") {
        if (w.size() != 2) throw std::invalid_argument("usage: wait SECONDS");
        a.kind = ScriptAction::Kind::kWait;
        a.value = number(w[1], "seconds");
        if (!(a.value >= 0 && a.value <= 86400))
          throw std::invalid_argument("wait must be 0 .. 86400 s");
      } else if (verb == "debug-stall") {
        a.kind = ScriptAction::Kind::kDebugStall;
      } else if (verb == "stop") {
        if (w.size() != 1) throw std::invalid_argument("usage: stop");
        a.kind = ScriptAction::Kind::kStop;
      } else {
        throw std::invalid_argument(
            "unknown action (arm, disarm, reset, setpoint, move, wait, stop, debug-stall)");
      }
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(fmt::format("--run action {} '{}': {}", n, a.text, e.what()));
    }
    out.push_back(std::move(a));
  }
  return out;
}

}  // namespace nanoloop::daemon
