#pragma once
// A double as JSON: the number, or null where it is NaN or infinite (JSON has neither). Every
// JSON writer (design, simulate, identify, model files, move, the stability gate's verdict,
// tracking metrics, trip reports, the measured loop) writes its numbers through this one.

#include <cmath>
#include <nlohmann/json.hpp>

namespace nanoloop::daemon {

[[nodiscard]] inline nlohmann::json json_number(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

}  // namespace nanoloop::daemon
