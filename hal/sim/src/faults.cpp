#include "nanoloop/hal/faults.hpp"

#include <fmt/format.h>

#include <cmath>
#include <ranges>

#include "nanoloop/hal/options.hpp"
#include "nanoloop/hal/sensor.hpp"

namespace nanoloop::hal {

std::string_view to_string(FaultKind k) noexcept {
  switch (k) {
    case FaultKind::kDropout:
      return "dropout";
    case FaultKind::kStuck:
      return "stuck";
    case FaultKind::kNan:
      return "nan";
    case FaultKind::kNoiseBurst:
      return "noise-burst";
    case FaultKind::kSaturation:
      return "saturation";
    case FaultKind::kSlowCycle:
      return "slow-cycle";
  }
  return "?";
}

std::optional<FaultKind> fault_kind_from_string(std::string_view s) noexcept {
  for (const FaultKind k :
       {FaultKind::kDropout, FaultKind::kStuck, FaultKind::kNan, FaultKind::kNoiseBurst,
        FaultKind::kSaturation, FaultKind::kSlowCycle}) {
    if (to_string(k) == s) return k;
  }
  return std::nullopt;
}

namespace {

constexpr std::uint64_t kOpenEnd = UINT64_MAX;

// First cycle k with k T >= t, with t on the grid within 1e-9 of a sample counting as on it.
std::uint64_t first_cycle_at_or_after(double t_s, double dt_s) {
  if (std::isinf(t_s)) return kOpenEnd;
  const double n = t_s / dt_s;
  const double r = std::round(n);
  const double k = std::abs(n - r) <= 1e-9 ? r : std::ceil(n);
  if (k >= 1.8e19) return kOpenEnd;
  return static_cast<std::uint64_t>(k);
}

std::string channel_list(std::span<const ChannelInfo> inputs,
                         std::span<const ChannelInfo> outputs) {
  const auto name = std::views::transform(&ChannelInfo::name);
  if (inputs.empty() || outputs.empty())
    return fmt::format("{}{}", fmt::join(inputs | name, ", "), fmt::join(outputs | name, ", "));
  return fmt::format("{}, {}", fmt::join(inputs | name, ", "), fmt::join(outputs | name, ", "));
}

}  // namespace

FaultInjector::FaultInjector(const std::vector<FaultSpec>& schedule,
                             std::span<const ChannelInfo> inputs,
                             std::span<const ChannelInfo> outputs, double dt_s, std::uint64_t seed)
    : delivered_(inputs.size(), 0.0), in_dropout_(inputs.size(), 0) {
  for (const ChannelInfo& c : inputs) input_ranges_.push_back(c.range);
  faults_.reserve(schedule.size());
  for (std::size_t i = 0; i < schedule.size(); ++i) {
    const FaultSpec& f = schedule[i];
    const std::string key = "faults[" + std::to_string(i) + "]";
    if (!(f.t_start_s >= 0.0) || !std::isfinite(f.t_start_s))
      throw OptionError(key + ".t-start-s", "must be finite and >= 0");
    if (!(f.t_end_s > f.t_start_s))
      throw OptionError(key + ".t-end-s", "must be later than t-start-s");
    if (!std::isfinite(f.parameter)) throw OptionError(key + ".parameter", "must be finite");
    const bool needs_positive = f.kind == FaultKind::kNoiseBurst ||
                                f.kind == FaultKind::kSaturation || f.kind == FaultKind::kSlowCycle;
    if (needs_positive && !(f.parameter >= 0.0))
      throw OptionError(key + ".parameter",
                        std::string("must be >= 0 for ") + std::string(to_string(f.kind)));
    Active a{f.kind,
             false,
             0,
             first_cycle_at_or_after(f.t_start_s, dt_s),
             first_cycle_at_or_after(f.t_end_s, dt_s),
             f.parameter,
             derive_seed(seed, key),
             std::mt19937_64{},
             {}};
    if (f.kind != FaultKind::kSlowCycle) {
      if (const auto in = find_channel(inputs, f.channel)) {
        a.channel = *in;
      } else if (const auto out = find_channel(outputs, f.channel)) {
        if (f.kind == FaultKind::kNan)
          throw OptionError(key + ".kind", "nan faults apply to input channels only (\"" +
                                               f.channel + "\" is an output)");
        a.channel = *out;
        a.on_output = true;
      } else {
        throw OptionError(key + ".channel", "no channel \"" + f.channel + "\" (channels: " +
                                                channel_list(inputs, outputs) + ")");
      }
    }
    a.rng.seed(a.seed);
    faults_.push_back(std::move(a));
  }
}

void FaultInjector::reset() noexcept {
  for (Active& a : faults_) {
    a.rng.seed(a.seed);
    a.normal.reset();
  }
  for (double& v : delivered_) v = 0.0;
  for (std::uint8_t& d : in_dropout_) d = 0;
}

void FaultInjector::apply_inputs(std::uint64_t k, std::span<Sample> samples) noexcept {
  for (std::uint8_t& d : in_dropout_) d = 0;
  for (Active& a : faults_) {
    if (a.on_output || a.kind == FaultKind::kSlowCycle || !a.active(k)) continue;
    Sample& s = samples[a.channel];
    switch (a.kind) {
      case FaultKind::kDropout:
        in_dropout_[a.channel] = 1;
        break;
      case FaultKind::kStuck:
        s.value = a.parameter;
        s.status = classify(input_ranges_[a.channel], s.value);
        break;
      case FaultKind::kNan:
        s.value = std::numeric_limits<double>::quiet_NaN();
        s.status = SampleStatus::kFault;
        break;
      case FaultKind::kNoiseBurst:
        s.value += a.parameter * a.normal(a.rng);
        if (s.status == SampleStatus::kOk) s.status = classify(input_ranges_[a.channel], s.value);
        break;
      case FaultKind::kSaturation:
        if (s.value > a.parameter || s.value < -a.parameter) {
          s.value = s.value > 0.0 ? a.parameter : -a.parameter;
          s.status = SampleStatus::kOutOfRange;
        }
        break;
      case FaultKind::kSlowCycle:
        break;
    }
  }
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (in_dropout_[i] != 0) {
      samples[i] = {delivered_[i], SampleStatus::kStale};
    } else {
      delivered_[i] = samples[i].value;
    }
  }
}

void FaultInjector::apply_outputs(std::uint64_t k, std::span<double> values,
                                  std::span<const double> previous) noexcept {
  for (Active& a : faults_) {
    if (!a.on_output || !a.active(k)) continue;
    double& v = values[a.channel];
    switch (a.kind) {
      case FaultKind::kDropout:
        v = previous[a.channel];
        break;
      case FaultKind::kStuck:
        v = a.parameter;
        break;
      case FaultKind::kNoiseBurst:
        v += a.parameter * a.normal(a.rng);
        break;
      case FaultKind::kSaturation:
        v = v > a.parameter ? a.parameter : (v < -a.parameter ? -a.parameter : v);
        break;
      case FaultKind::kNan:
      case FaultKind::kSlowCycle:
        break;
    }
  }
}

double FaultInjector::extra_latency_s(std::uint64_t k) const noexcept {
  double t = 0.0;
  for (const Active& a : faults_) {
    if (a.kind == FaultKind::kSlowCycle && a.active(k)) t += a.parameter;
  }
  return t;
}

}  // namespace nanoloop::hal
