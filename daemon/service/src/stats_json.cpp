#include "nanoloop/daemon/stats_json.hpp"

namespace nanoloop::daemon {

using nlohmann::json;

namespace {

json summary_json(const rt::LatencySummary& s) {
  return {{"min", s.min_ns}, {"p50", s.p50_ns},   {"p99", s.p99_ns}, {"p999", s.p999_ns},
          {"max", s.max_ns}, {"mean", s.mean_ns}, {"count", s.count}};
}

}  // namespace

json stats_json(const StatsInputs& in) {
  const RtStats s = in.loop.stats();
  json faults = json::object();
  for (std::size_t c = 1; c < kFaultCauses; ++c)
    faults[std::string(to_string(static_cast<FaultCause>(c)))] = s.loop.trips[c];
  json dds_json = {{"enabled", in.bridge != nullptr}};
  if (in.bridge != nullptr) {
    const dds::Bridge::Counters c = in.bridge->counters();
    dds_json["domain"] = in.bridge->participant().domain();
    dds_json["requests_accepted"] = in.bridge->handler().accepted();
    dds_json["requests_rejected"] = in.bridge->handler().rejected();
    dds_json["other_daemon_samples"] = in.bridge->handler().other_daemon();
    dds_json["replies"] = c.replies;
    dds_json["telemetry_messages"] = c.telemetry_messages;
    dds_json["telemetry_samples"] = c.telemetry_samples;
    dds_json["telemetry_batch"] = in.bridge->batch_size();
    dds_json["decimated_messages"] = c.decimated_messages;
    dds_json["decimated_samples"] = c.decimated_samples;
    dds_json["decimated_every"] = in.bridge->decimated_every();
    dds_json["status_messages"] = c.status_messages;
    dds_json["write_errors"] = c.write_errors;
    dds_json["publisher_cpu_s"] = c.publisher_cpu_s;  // CPU time of the threads, whole run
    dds_json["reader_cpu_s"] = c.reader_cpu_s;
    dds_json["clients_remembered"] = c.clients_remembered;
    dds_json["clients_evicted"] = c.clients_evicted;
  }
  json axes = json::object();
  const CycleRecord last = in.loop.latest();
  for (std::size_t i = 0; i < in.config.axes.size(); ++i)
    axes[in.config.axes[i].name] = {{"state", to_string(last.axes[i].state)},
                                    {"cause", to_string(last.axes[i].cause)}};
  return {{"rate_hz", in.config.rate_hz},
          {"run_time_s", in.run_time_s},
          {"cycles", s.cycles},
          {"overruns", s.overruns},
          {"skipped_periods", s.skipped_periods},
          {"faults", faults},
          {"wake_latency_ns", summary_json(s.wake_latency)},
          {"exec_time_ns", summary_json(s.exec_time)},
          {"period_ns", summary_json(s.period)},
          {"telemetry_dropped", s.telemetry_dropped},
          {"commands_applied", s.loop.commands_applied},
          {"commands_ignored", s.loop.commands_ignored},
          {"realtime", s.realtime},
          {"wait", in.config.realtime.wait == rt::WaitMode::kHybrid ? "hybrid" : "sleep"},
          {"rt_thread",
           {{"allocations", s.rt_allocations.allocations},
            {"minor_page_faults", s.rt_page_faults.minor},
            {"major_page_faults", s.rt_page_faults.major}}},
          {"axes", axes},
          {"moves", in.moves},
          {"trips", in.trips},
          {"events_dropped", s.events_dropped},
          {"dds", dds_json},
          {"stop_reason", in.stop_reason}};
}

}  // namespace nanoloop::daemon
