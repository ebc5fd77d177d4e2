#include "nanoloop/daemon/tracking_metrics.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

[[noreturn]] void reject(const std::string& what) {
  throw std::invalid_argument("tracking metrics: " + what);
}

void check_finite(std::span<const double> v, const char* name) {
  for (std::size_t k = 0; k < v.size(); ++k)
    if (!std::isfinite(v[k]))
      reject(fmt::format("{}[{}] is {}; metrics need finite samples", name, k, v[k]));
}

void check_signals(std::span<const double> r, std::span<const double> y) {
  if (r.empty()) reject("the record is empty");
  if (r.size() != y.size())
    reject(fmt::format("reference has {} samples but measurement has {}", r.size(), y.size()));
  check_finite(r, "reference");
  check_finite(y, "measurement");
}

void check_record(std::span<const double> t, std::span<const double> r, std::span<const double> y) {
  check_signals(r, y);
  if (t.size() != r.size())
    reject(fmt::format("time has {} samples but reference has {}", t.size(), r.size()));
  check_finite(t, "time");
  for (std::size_t k = 1; k < t.size(); ++k)
    if (!(t[k] > t[k - 1]))
      reject(fmt::format("time must increase strictly, but t[{}] = {} follows t[{}] = {}", k, t[k],
                         k - 1, t[k - 1]));
}

// S = r_f - start_reference, checked.
double step_size(std::span<const double> r, double start_reference) {
  if (!std::isfinite(start_reference))
    reject(fmt::format("start reference is {}; it must be finite", start_reference));
  const double S = r.back() - start_reference;
  if (S == 0.0)
    reject(
        fmt::format("the final reference equals the start reference ({}): a step of zero "
                    "has no overshoot or settling time",
                    start_reference));
  return S;
}

struct ErrorStats {
  double rms = 0.0, max = 0.0;
};

ErrorStats error_stats(std::span<const double> r, std::span<const double> y, std::size_t first,
                       std::size_t last /* exclusive */) {
  double sum_sq = 0.0, max_abs = 0.0;
  for (std::size_t k = first; k < last; ++k) {
    const double e = r[k] - y[k];
    sum_sq += e * e;
    max_abs = std::max(max_abs, std::abs(e));
  }
  return {std::sqrt(sum_sq / static_cast<double>(last - first)), max_abs};
}

}  // namespace

double rms_error(std::span<const double> reference, std::span<const double> measurement) {
  check_signals(reference, measurement);
  return error_stats(reference, measurement, 0, reference.size()).rms;
}

double max_error(std::span<const double> reference, std::span<const double> measurement) {
  check_signals(reference, measurement);
  return error_stats(reference, measurement, 0, reference.size()).max;
}

double final_error(std::span<const double> reference, std::span<const double> measurement) {
  check_signals(reference, measurement);
  return reference.back() - measurement.back();
}

double overshoot_pct(std::span<const double> reference, std::span<const double> measurement,
                     double start_reference) {
  check_signals(reference, measurement);
  const double S = step_size(reference, start_reference);
  const double r_f = reference.back();
  double past = 0.0;  // furthest excursion beyond r_f in the direction of the move
  for (const double y : measurement) past = std::max(past, std::copysign(1.0, S) * (y - r_f));
  return 100.0 * past / std::abs(S);
}

double settling_time_ms(std::span<const double> t_s, std::span<const double> reference,
                        std::span<const double> measurement, double start_reference,
                        std::optional<double> t_start_s, double band) {
  check_record(t_s, reference, measurement);
  const double S = step_size(reference, start_reference);
  if (!(band > 0.0) || !std::isfinite(band))
    reject(fmt::format("settling band is {}; it must be a fraction > 0 (0.02 = 2 %)", band));
  const double t0 = t_start_s.value_or(t_s.front());
  if (!std::isfinite(t0) || t0 > t_s.back())
    reject(fmt::format("start of the move t = {} s lies outside the record [{}, {}] s", t0,
                       t_s.front(), t_s.back()));

  const double r_f = reference.back();
  const double b = band * std::abs(S);
  const std::size_t n = t_s.size();
  const auto first =
      static_cast<std::size_t>(std::lower_bound(t_s.begin(), t_s.end(), t0) - t_s.begin());

  // The last sample outside the band, searching back from the end.
  std::size_t k = n;
  for (std::size_t i = n; i-- > first;) {
    if (std::abs(measurement[i] - r_f) > b) {
      k = i;
      break;
    }
  }
  if (k == n) return 0.0;       // inside the band throughout
  if (k == n - 1) return kNaN;  // still outside when the record ends
  // Interpolate the entry into the band between sample k (outside) and k+1 (inside).
  const double d_k = measurement[k] - r_f;
  const double d_k1 = measurement[k + 1] - r_f;
  const double edge = std::copysign(b, d_k);
  const double f = (d_k - edge) / (d_k - d_k1);
  const double t_in = t_s[k] + f * (t_s[k + 1] - t_s[k]);
  return 1e3 * (t_in - t0);
}

StepMetrics step_metrics(std::span<const double> t_s, std::span<const double> reference,
                         std::span<const double> measurement, double start_reference,
                         std::optional<double> t_start_s, double band) {
  StepMetrics m;
  m.settling_time_ms =
      settling_time_ms(t_s, reference, measurement, start_reference, t_start_s, band);
  m.overshoot_pct = overshoot_pct(reference, measurement, start_reference);
  const ErrorStats e = error_stats(reference, measurement, 0, reference.size());
  m.rms_error = e.rms;
  m.max_error = e.max;
  m.final_error = reference.back() - measurement.back();
  return m;
}

PeriodicMetrics periodic_metrics(std::span<const double> t_s, std::span<const double> reference,
                                 std::span<const double> measurement, double transient_s,
                                 std::optional<double> period_s) {
  check_record(t_s, reference, measurement);
  if (!(transient_s >= 0.0) || !std::isfinite(transient_s))
    reject(fmt::format("transient window is {} s; it must be >= 0", transient_s));
  if (period_s && (!(*period_s > 0.0) || !std::isfinite(*period_s)))
    reject(fmt::format("period is {} s; it must be > 0", *period_s));

  const std::size_t n = t_s.size();
  // Mean sample spacing, for the tolerances below (a record of one sample has none).
  const double dt = n > 1 ? (t_s.back() - t_s.front()) / static_cast<double>(n - 1) : 0.0;
  // A sample counts as after the transient if its time matches t0 + transient_s up to rounding.
  const double t_w = t_s.front() + transient_s - 1e-9 * dt;
  const auto first =
      static_cast<std::size_t>(std::lower_bound(t_s.begin(), t_s.end(), t_w) - t_s.begin());
  if (first == n)
    reject(fmt::format("no sample after the transient window of {} s; the record ends at {} s",
                       transient_s, t_s.back()));

  std::size_t last = n;
  if (period_s) {
    // Each sample stands for one sample period, so the window [t_first, t_back + dt) spans
    // whole periods when P/dt samples per period fit an integer number of times.
    const double span_s = t_s.back() + dt - t_s[first];
    const double periods = std::floor(span_s / *period_s + 1e-9);
    if (periods < 1.0)
      reject(fmt::format("the {} s after the transient window hold less than one period of {} s",
                         span_s, *period_s));
    const double t_end = t_s[first] + periods * *period_s - 0.5 * dt;
    last = static_cast<std::size_t>(std::lower_bound(t_s.begin(), t_s.end(), t_end) - t_s.begin());
    last = std::max(last, first + 1);
  }

  const ErrorStats e = error_stats(reference, measurement, first, last);
  PeriodicMetrics m;
  m.rms_error = e.rms;
  m.max_error = e.max;
  m.window_start_s = t_s[first];
  m.window_end_s = t_s[last - 1];
  m.samples = last - first;
  return m;
}

nlohmann::json to_json(const StepMetrics& m) {
  return {{"overshoot_pct", m.overshoot_pct},
          {"settling_time_ms", json_number(m.settling_time_ms)},
          {"rms_error", m.rms_error},
          {"max_error", m.max_error},
          {"final_error", m.final_error}};
}

nlohmann::json to_json(const PeriodicMetrics& m) {
  return {{"rms_error", m.rms_error},
          {"max_error", m.max_error},
          {"window_start_s", m.window_start_s},
          {"window_end_s", m.window_end_s},
          {"samples", m.samples}};
}

std::optional<std::size_t> move_start(
    std::size_t samples, const std::function<double(std::size_t k, std::size_t axis)>& reference,
    std::span<const double> start, std::size_t from, bool starts_at_start) {
  for (std::size_t k = from; k < samples; ++k) {
    bool moved = false;
    for (std::size_t i = 0; i < start.size(); ++i) moved = moved || reference(k, i) != start[i];
    if (!moved) continue;
    if (starts_at_start && k > from) return k - 1;
    return k;
  }
  return std::nullopt;
}

}  // namespace nanoloop::daemon
