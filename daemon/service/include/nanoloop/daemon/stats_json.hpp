#pragma once
// nanoloopd's --stats-json: the run's statistics as one JSON object (README "nanoloopd" lists
// the keys), written once on exit.

#include <nlohmann/json.hpp>
#include <string>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/dds/bridge.hpp"
#include "nanoloop/daemon/rt_loop.hpp"

namespace nanoloop::daemon {

struct StatsInputs {
  const Config& config;
  const RtLoop& loop;           ///< stopped: its stats and latest record are final
  const dds::Bridge* bridge;    ///< nullptr with dds.enabled: false
  double run_time_s = 0.0;      ///< from READY to the stop
  const nlohmann::json& moves;  ///< every move, from --run and over DDS
  const nlohmann::json& trips;  ///< the trips as logged
  const std::string& stop_reason;
};

[[nodiscard]] nlohmann::json stats_json(const StatsInputs& in);

}  // namespace nanoloop::daemon
