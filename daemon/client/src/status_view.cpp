// `nanoloop status`: what each daemon's Status says, as text or JSON.
#include <fmt/format.h>

#include <chrono>
#include <cmath>

#include "nanoloop/daemon/client/commands.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"

namespace nanoloop::daemon::client {

using nlohmann::json;

namespace {

double age_s(const DaemonStatus& d, Clock::time_point now) {
  return std::chrono::duration<double>(now - d.received).count();
}

json latency_json(const LatencyNs& l) {
  return {{"min", l.min}, {"p50", l.p50}, {"p99", l.p99}, {"p999", l.p999}, {"max", l.max}};
}

// {"count": N, "bins": [[lo_ns, width_ns, count], ...]}: compact, the page draws it as bars.
json histogram_json(const HistogramNs& h) {
  json bins = json::array();
  for (const HistogramBinNs& b : h.bins) bins.push_back({b.lo_ns, b.width_ns, b.count});
  return {{"count", h.count}, {"bins", bins}};
}

std::string why_lost(const DaemonStatus& d, Clock::time_point now) {
  if (d.writer_gone) return "its status writer is gone (nanoloopd stopped)";
  return fmt::format("no status for {:.1f} s (deadline {} ms)", age_s(d, now),
                     dds::kStatusDeadline.count());
}

std::string us(std::uint64_t ns) { return fmt::format("{:.1f}", static_cast<double>(ns) / 1e3); }

}  // namespace

json status_json(const Session& s, Clock::time_point now) {
  json daemons = json::array();
  for (const auto& [name, d] : s.daemons()) {
    json axes = json::array();
    for (const AxisStatus& a : d.axes)
      axes.push_back({{"name", a.name},
                      {"state", dds::state_name(a.state)},
                      {"fault", a.fault},
                      {"controller", a.controller},
                      {"reference", a.reference},
                      {"measurement", a.measurement},
                      {"output", a.output},
                      {"sensor", a.sensor},
                      {"sensor_unit", a.sensor_unit},
                      {"actuator", a.actuator},
                      {"actuator_unit", a.actuator_unit},
                      {"learning",
                       {{"state", a.learning.state},
                        {"detail", a.learning.detail},
                        {"trajectory", a.learning.spec},
                        {"iteration", a.learning.iteration},
                        {"rms_error", a.learning.rms_error},
                        {"kept_iteration", a.learning.kept_iteration}}}});
    const bool lost = d.lost(now);
    json j = {{"name", name},
              {"alive", !lost},
              {"lost", lost},
              {"status_age_s", age_s(d, now)},
              {"rate_hz", d.rate_hz},
              {"realtime", d.realtime},
              {"axes", axes},
              {"cycles", d.cycles},
              {"overruns", d.overruns},
              {"trips", d.trips},
              {"commands_rejected", d.commands_rejected},
              {"telemetry_dropped", d.telemetry_dropped},
              {"wake_latency_ns", latency_json(d.wake_latency)},
              {"exec_time_ns", latency_json(d.exec_time)},
              {"wake_latency_histogram", histogram_json(d.wake_latency_histogram)},
              {"exec_time_histogram", histogram_json(d.exec_time_histogram)},
              {"telemetry_decimated_every", d.telemetry_decimated_every}};
    if (lost) j["lost_reason"] = why_lost(d, now);
    daemons.push_back(j);
  }
  return {{"domain", s.endpoint().domain}, {"daemons", daemons}};
}

std::string status_text(const Session& s, Clock::time_point now) {
  std::string out;
  for (const auto& [name, d] : s.daemons()) {
    if (d.lost(now)) {
      out += fmt::format("daemon {}  LOST: {}; last seen:\n", name, why_lost(d, now));
    } else {
      out += fmt::format("daemon {}  {:g} Hz, {}\n", name, d.rate_hz,
                         d.realtime ? "real-time" : "NOT real-time (best-effort)");
    }
    out += fmt::format("  {:<8} {:<9} {:<16} {:<17} {:>14} {:>14} {:>12}\n", "axis", "state",
                       "fault", "controller", "reference", "measurement", "output");
    for (const AxisStatus& a : d.axes)
      out += fmt::format("  {:<8} {:<9} {:<16} {:<17} {:>14.6e} {:>14.6e} {:>12.4e}\n", a.name,
                         dds::state_name(a.state), a.fault, a.controller, a.reference,
                         a.measurement, a.output);
    for (const AxisStatus& a : d.axes)
      if (a.learning.state != "off")
        out += fmt::format("  {} learning: {}, iteration {}, last period's rms error {:.4g}{}{}\n",
                           a.name, a.learning.state, a.learning.iteration, a.learning.rms_error,
                           a.learning.spec.empty() ? "" : ", " + a.learning.spec,
                           a.learning.detail.empty() ? "" : " (" + a.learning.detail + ")");
    out += fmt::format(
        "  cycles {}, overruns {}, trips {}, commands rejected {}, telemetry dropped {}\n",
        d.cycles, d.overruns, d.trips, d.commands_rejected, d.telemetry_dropped);
    out += fmt::format("  wake latency [us]  min {}  p50 {}  p99 {}  p99.9 {}  max {}\n",
                       us(d.wake_latency.min), us(d.wake_latency.p50), us(d.wake_latency.p99),
                       us(d.wake_latency.p999), us(d.wake_latency.max));
    out += fmt::format("  exec time    [us]  min {}  p50 {}  p99 {}  p99.9 {}  max {}\n",
                       us(d.exec_time.min), us(d.exec_time.p50), us(d.exec_time.p99),
                       us(d.exec_time.p999), us(d.exec_time.max));
  }
  return out;
}

}  // namespace nanoloop::daemon::client
