#include "nanoloop/daemon/loop_core.hpp"

#include <fmt/format.h>

#include <stdexcept>

namespace nanoloop::daemon {

namespace {
std::string channel_list(std::span<const hal::ChannelInfo> channels) {
  std::string s;
  for (const hal::ChannelInfo& c : channels) s += (s.empty() ? "" : ", ") + c.name;
  return s.empty() ? "none" : s;
}
}  // namespace

LoopCore::LoopCore(const Config& config, hal::Backend& backend)
    : backend_(&backend), period_s_(config.period_s()) {
  if (config.axes.size() > kMaxAxes)
    throw ConfigError(fmt::format("{}: {} axes configured, at most {} are supported", config.file,
                                  config.axes.size(), kMaxAxes));
  for (const AxisConfig& a : config.axes) {
    const auto in = hal::find_channel(backend.inputs(), a.sensor);
    if (!in)
      throw ConfigError(fmt::format("{}:{}: axes.{}.sensor: '{}' is not an input channel of the {} backend (inputs: {})",
                                    config.file, a.line, a.name, a.sensor, backend.kind(), channel_list(backend.inputs())));
    const auto out = hal::find_channel(backend.outputs(), a.actuator);
    if (!out)
      throw ConfigError(fmt::format("{}:{}: axes.{}.actuator: '{}' is not an output channel of the {} backend (outputs: {})",
                                    config.file, a.line, a.name, a.actuator, backend.kind(), channel_list(backend.outputs())));
    axes_.push_back({a.name, *in, *out, AxisPipeline(a.coefficients, a.limits)});
  }
  inputs_.resize(backend.inputs().size());
  outputs_.assign(backend.outputs().size(), 0.0);
  // Outputs not driven by an axis stay at 0 (their channel's rest value); driven ones start at
  // their axis's safe value.
  for (std::size_t i = 0; i < config.axes.size(); ++i) outputs_[axes_[i].actuator] = config.axes[i].safe_output;
}

std::size_t LoopCore::axis_index(const std::string& name) const {
  std::string names;
  for (std::size_t i = 0; i < axes_.size(); ++i) {
    if (axes_[i].name == name) return i;
    names += (names.empty() ? "" : ", ") + axes_[i].name;
  }
  throw std::invalid_argument(fmt::format("no axis '{}' in the configuration (axes: {})", name, names));
}

double LoopCore::measurement(std::size_t i) const noexcept { return inputs_[axes_[i].sensor].value; }

void LoopCore::step() noexcept {
  record_.read = backend_->read_inputs(inputs_);
  for (std::size_t i = 0; i < axes_.size(); ++i) {
    Axis& a = axes_[i];
    const hal::Sample& s = inputs_[a.sensor];
    AxisRecord& r = record_.axes[i];
    r.sensor = s.status;
    r.sample = a.pipeline.step(s.value);
    outputs_[a.actuator] = r.sample.output;
  }
  record_.write = backend_->write_outputs(outputs_);
  record_.t_s = static_cast<double>(record_.cycle) * period_s_;
  ++record_.cycle;
}

}  // namespace nanoloop::daemon
