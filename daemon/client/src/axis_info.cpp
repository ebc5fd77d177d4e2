#include "nanoloop/daemon/client/axis_info.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <thread>

#include "nanoloop/daemon/dds/axis_info.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"

namespace nanoloop::daemon::client {

AxisInfoCache::AxisInfoCache(const dds::Participant& p)
    : reader_(dds::create_reader<nanoloop_msg_AxisInfo>(p)) {}

bool AxisInfoCache::poll() {
  bool changed = false;
  (void)reader_.take(
      [&](const nanoloop_msg_AxisInfo& m) {
        try {
          Entry e{m.revision, dds::from_axis_info(m)};
          Entry& slot = entries_[{dds::from(m.daemon), dds::from(m.axis)}];
          slot = std::move(e);
          changed = true;
        } catch (const std::exception& ex) {
          last_error_ = ex.what();
        }
      },
      1024);
  return changed;
}

const AxisInfoCache::Entry* AxisInfoCache::find(const std::string& daemon,
                                                const std::string& axis) const {
  const auto it = entries_.find({daemon, axis});
  return it == entries_.end() ? nullptr : &it->second;
}

const AxisInfoCache::Entry* AxisInfoCache::wait(const std::string& daemon, const std::string& axis,
                                                Clock::time_point until,
                                                std::uint64_t min_revision) {
  for (;;) {
    poll();
    const Entry* e = find(daemon, axis);
    if (e != nullptr && e->revision >= min_revision) return e;
    if (Clock::now() >= until) return nullptr;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

nlohmann::json info_json(const std::string& daemon, const std::string& axis,
                         const AxisInfoCache::Entry& e) {
  nlohmann::json j = {{"daemon", daemon}, {"axis", axis}, {"revision", e.revision}};
  j.update(to_json(e.info));
  return j;
}

namespace {
std::string limit(double v, const std::string& unit) {
  return std::isfinite(v) ? fmt::format("{:g}{}{}", v, unit.empty() ? "" : " ", unit) : "none";
}
}  // namespace

std::string info_text(const std::string& daemon, const std::string& axis,
                      const AxisInfoCache::Entry& e) {
  const ControllerInfo& i = e.info;
  std::string out = fmt::format("{} axis {}: {} at {:g} Hz (revision {})\n", daemon, axis, i.method,
                                i.rate_hz, e.revision);
  out += "  parameters:\n";
  for (const ParamValue& p : i.parameters)
    out += fmt::format("    {:<20} {:g}{}{}\n", p.key, p.value, p.unit.empty() ? "" : " ", p.unit);
  out += fmt::format(
      "  limits: reference [{}, {}], slew {}/s, output [{}, {}], following error {:g}, "
      "saturation time {}\n",
      limit(i.limits.ref_min, ""), limit(i.limits.ref_max, ""), limit(i.limits.slew_per_s, ""),
      limit(i.output.min, ""), limit(i.output.max, ""), i.following_error_max,
      i.saturation_max_s > 0 ? fmt::format("{:g} s", i.saturation_max_s) : std::string("off"));
  if (i.filters.empty()) {
    out += "  filters: none\n";
  } else {
    out += "  filters:\n";
    for (const auto& f : i.filters) out += fmt::format("    {}\n", f.describe());
  }
  out += fmt::format("  design plant ({}): {}\n", i.plant_kind, i.plant.to_string());
  const controllers::RuntimeCoefficients& k = i.coefficients;
  const auto n = static_cast<std::size_t>(k.n);
  out += fmt::format(
      "  discrete controller (order {}, dt {:g} s): x[k+1] = A x[k] + B [r; y], u = C x[k] + D "
      "[r; y]\n",
      k.n, k.dt_s);
  for (std::size_t r = 0; r < n; ++r) {
    std::vector<std::string> row;
    for (std::size_t c = 0; c < n; ++c) row.push_back(fmt::format("{:.9g}", k.A[r * n + c]));
    out += fmt::format("    A[{}] = [{}]  B[{}] = [{:.9g}, {:.9g}]  C[{}] = {:.9g}\n", r,
                       fmt::join(row, ", "), r, k.B[r * 2], k.B[r * 2 + 1], r, k.C[r]);
  }
  out += fmt::format("    D = [{:.9g}, {:.9g}]\n", k.D[0], k.D[1]);
  return out;
}

}  // namespace nanoloop::daemon::client
