#include "nanoloop/hal/sim_backend.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>

#include "nanoloop/hal/registry.hpp"

namespace nanoloop::hal {

// --- devices: one plant behind its channels ---------------------------------------------------

class SimBackend::Device {
 public:
  virtual ~Device() = default;
  Device() = default;
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  virtual void reset() noexcept = 0;
  /// Raw readings of this device's inputs at the current sample instant.
  virtual void measure(std::span<RawReading> raw) noexcept = 0;
  /// Applies this device's outputs (raw) for one sample and advances.
  virtual void advance(std::span<const double> raw) noexcept = 0;
  /// Linear model from local output `out` to local input `in`, if they are one axis.
  [[nodiscard]] virtual std::optional<controllers::TransferFunction> model(
      std::size_t out, std::size_t in) const = 0;

  std::size_t in_offset = 0;
  std::size_t in_count = 0;
  std::size_t out_offset = 0;
  std::size_t out_count = 0;
};

namespace {

using Device = SimBackend::Device;

struct ChannelSink {
  std::vector<ChannelInfo>& inputs;
  std::vector<Range>& reach;  ///< one per input
  std::vector<ChannelInfo>& outputs;
  double dt_s;
  std::uint64_t seed;

  /// `travel`: how far the plant itself can move (a stroke); what the sensor can read bounds it
  /// too.
  Sensor sensor_input(const std::string& name, const std::string& unit, const SensorSpec& s,
                      Range travel = {}) const {
    const Range r = s.si_range();
    inputs.push_back({name, Direction::kInput, unit, s.scaling(), r});
    reach.push_back({std::max(r.min, travel.min), std::min(r.max, travel.max)});
    return Sensor(s, dt_s, derive_seed(seed, name));
  }
  void monitor_input(const std::string& name, const std::string& unit, Range range) const {
    inputs.push_back({name, Direction::kInput, unit, Scaling{}, range});
    reach.push_back(range);
  }
  void actuator(const std::string& name, const std::string& unit, double limit) const {
    outputs.push_back({name, Direction::kOutput, unit, Scaling{}, Range{-limit, limit}});
  }
};

class FsmDevice final : public Device {
 public:
  FsmDevice(const std::string& n, const FsmSpec& spec, const ChannelSink& sink)
      : plant_(spec, sink.dt_s),
        sensors_{make(sink, n + ".x.angle", spec), make(sink, n + ".y.angle", spec)} {
    sink.actuator(n + ".x.current", "A", spec.current_limit_a);
    sink.actuator(n + ".y.current", "A", spec.current_limit_a);
  }
  void reset() noexcept override {
    plant_.reset();
    for (Sensor& s : sensors_) s.reset();
  }
  void measure(std::span<RawReading> raw) noexcept override {
    raw[0] = sensors_[0].measure(plant_.angle(0));
    raw[1] = sensors_[1].measure(plant_.angle(1));
  }
  void advance(std::span<const double> raw) noexcept override { plant_.step({raw[0], raw[1]}); }
  std::optional<controllers::TransferFunction> model(std::size_t out,
                                                     std::size_t in) const override {
    if (out == in && out < 2) return plant_.continuous_model();
    return std::nullopt;
  }

 private:
  static Sensor make(const ChannelSink& sink, const std::string& name, const FsmSpec& spec) {
    return sink.sensor_input(name, "rad", spec.sensor);
  }
  Fsm plant_;
  std::array<Sensor, 2> sensors_;
};

class PiezoDevice final : public Device {
 public:
  PiezoDevice(const std::string& n, const PiezoStageSpec& spec, const ChannelSink& sink)
      : plant_(spec, sink.dt_s),
        sensors_{sink.sensor_input(n + ".x.position", "m", spec.sensor, stroke(spec)),
                 sink.sensor_input(n + ".y.position", "m", spec.sensor, stroke(spec))} {
    const Range rails{spec.amplifier.min_v, spec.amplifier.max_v};
    sink.monitor_input(n + ".x.stack_voltage", "V", rails);
    sink.monitor_input(n + ".y.stack_voltage", "V", rails);
    sink.actuator(n + ".x.u", "V", spec.daq_range_v);
    sink.actuator(n + ".y.u", "V", spec.daq_range_v);
  }
  void reset() noexcept override {
    plant_.reset();
    for (Sensor& s : sensors_) s.reset();
  }
  void measure(std::span<RawReading> raw) noexcept override {
    raw[0] = sensors_[0].measure(plant_.position(0));
    raw[1] = sensors_[1].measure(plant_.position(1));
    raw[2] = {plant_.stack_voltage(0), false};
    raw[3] = {plant_.stack_voltage(1), false};
  }
  void advance(std::span<const double> raw) noexcept override { plant_.step({raw[0], raw[1]}); }
  std::optional<controllers::TransferFunction> model(std::size_t out,
                                                     std::size_t in) const override {
    if (out == in && out < 2) return plant_.continuous_model();  // x.u -> x.position
    return std::nullopt;
  }

 private:
  static Range stroke(const PiezoStageSpec& spec) {
    return {-0.5 * spec.stroke_m, 0.5 * spec.stroke_m};
  }
  PiezoStage plant_;
  std::array<Sensor, 2> sensors_;
};

// A plant with one actuator and one sensor: the rigid link (angle, torque) and the point mass
// (position, force) differ only in their channels' names and units and in what the sensor reads.
struct SisoChannels {
  const char* sensor;
  const char* sensor_unit;
  const char* actuator;
  const char* actuator_unit;
};

template <typename Plant, typename Spec, double (Plant::*kReading)() const noexcept>
class SisoDevice final : public Device {
 public:
  SisoDevice(const std::string& n, const Spec& spec, double actuator_limit, const SisoChannels& c,
             const ChannelSink& sink)
      : plant_(spec, sink.dt_s),
        sensor_(sink.sensor_input(n + c.sensor, c.sensor_unit, spec.sensor)) {
    sink.actuator(n + c.actuator, c.actuator_unit, actuator_limit);
  }
  void reset() noexcept override {
    plant_.reset();
    sensor_.reset();
  }
  void measure(std::span<RawReading> raw) noexcept override {
    raw[0] = sensor_.measure((plant_.*kReading)());
  }
  void advance(std::span<const double> raw) noexcept override { plant_.step(raw[0]); }
  std::optional<controllers::TransferFunction> model(std::size_t out,
                                                     std::size_t in) const override {
    if (out == 0 && in == 0) return plant_.continuous_model();
    return std::nullopt;
  }

 private:
  Plant plant_;
  Sensor sensor_;
};

using LinkDevice = SisoDevice<RigidLink, RigidLinkSpec, &RigidLink::angle>;
using MassDevice = SisoDevice<PointMass, PointMassSpec, &PointMass::position>;

std::unique_ptr<Device> make_device(const SimPlantSpec& p, const std::string& where,
                                    const ChannelSink& sink) {
  return std::visit(
      [&](const auto& spec) -> std::unique_ptr<Device> {
        using T = std::decay_t<decltype(spec)>;
        spec.validate(where);
        if constexpr (std::is_same_v<T, FsmSpec>)
          return std::make_unique<FsmDevice>(p.name, spec, sink);
        if constexpr (std::is_same_v<T, PiezoStageSpec>)
          return std::make_unique<PiezoDevice>(p.name, spec, sink);
        if constexpr (std::is_same_v<T, RigidLinkSpec>)
          return std::make_unique<LinkDevice>(p.name, spec, spec.torque_limit_n_m,
                                              SisoChannels{".angle", "rad", ".torque", "N m"},
                                              sink);
        if constexpr (std::is_same_v<T, PointMassSpec>)
          return std::make_unique<MassDevice>(p.name, spec, spec.force_limit_n,
                                              SisoChannels{".position", "m", ".force", "N"}, sink);
      },
      p.model);
}

void saturating_increment(std::uint16_t& n) noexcept {
  if (n != UINT16_MAX) ++n;
}

}  // namespace

// --- backend ----------------------------------------------------------------------------------

SimBackend::SimBackend(SimConfig config, double sample_period_s)
    : config_(std::move(config)), dt_s_(sample_period_s) {
  if (!(dt_s_ > 0.0) || !std::isfinite(dt_s_))
    throw std::invalid_argument("sim backend: sample period must be finite and > 0 (got " +
                                std::to_string(dt_s_) + " s)");
  const ChannelSink sink{inputs_, reach_, outputs_, dt_s_, config_.seed};
  for (std::size_t i = 0; i < config_.plants.size(); ++i) {
    const SimPlantSpec& p = config_.plants[i];
    const std::string where = "plants[" + std::to_string(i) + "]";
    if (p.name.empty() || p.name.find('.') != std::string::npos)
      throw OptionError(where + ".name", "\"" + p.name + "\" must be non-empty and contain no '.'");
    for (std::size_t j = 0; j < i; ++j) {
      if (config_.plants[j].name == p.name)
        throw OptionError(where + ".name", "\"" + p.name + "\" is already used by plants[" +
                                               std::to_string(j) + "]");
    }
    const std::size_t in0 = inputs_.size();
    const std::size_t out0 = outputs_.size();
    std::unique_ptr<Device> d = make_device(p, where, sink);
    d->in_offset = in0;
    d->out_offset = out0;
    d->in_count = inputs_.size() - in0;
    d->out_count = outputs_.size() - out0;
    devices_.push_back(std::move(d));
  }
  samples_.assign(inputs_.size(), Sample{});
  raw_in_.assign(inputs_.size(), RawReading{});
  applied_.assign(outputs_.size(), 0.0);
  next_.assign(outputs_.size(), 0.0);
  faults_ = std::make_unique<FaultInjector>(config_.faults, inputs_, outputs_, dt_s_, config_.seed);
}

SimBackend::~SimBackend() = default;

void SimBackend::open() {
  if (open_) throw std::runtime_error("sim backend: already open (close() it first)");
  for (auto& d : devices_) d->reset();
  faults_->reset();
  for (double& u : applied_) u = 0.0;
  k_ = 0;
  measure();
  open_ = true;
}

void SimBackend::measure() noexcept {
  const std::span<RawReading> raw(raw_in_);
  for (auto& d : devices_) d->measure(raw.subspan(d->in_offset, d->in_count));
  for (std::size_t i = 0; i < inputs_.size(); ++i) {
    const ChannelInfo& ch = inputs_[i];
    const double si = ch.scaling.to_si(raw_in_[i].raw);
    samples_[i] = {si, raw_in_[i].at_rail ? SampleStatus::kOutOfRange : classify(ch, si)};
  }
  faults_->apply_inputs(k_, samples_);
}

std::optional<controllers::TransferFunction> SimBackend::linear_model(std::size_t output,
                                                                      std::size_t input) const {
  for (const std::unique_ptr<Device>& d : devices_) {
    const bool has_out = output >= d->out_offset && output < d->out_offset + d->out_count;
    const bool has_in = input >= d->in_offset && input < d->in_offset + d->in_count;
    if (has_out && has_in) return d->model(output - d->out_offset, input - d->in_offset);
  }
  return std::nullopt;
}

CycleStatus SimBackend::read_inputs(std::span<Sample> samples) noexcept {
  CycleStatus st;
  if (!open_) {
    st.error = BackendError::kNotOpen;
    return st;
  }
  if (samples.size() != samples_.size()) {
    st.error = BackendError::kSizeMismatch;
    return st;
  }
  for (std::size_t i = 0; i < samples_.size(); ++i) samples[i] = samples_[i];
  st.extra_latency_s = faults_->extra_latency_s(k_);
  st.slow_cycle = st.extra_latency_s > 0.0;
  return st;
}

CycleStatus SimBackend::write_outputs(std::span<const double> values) noexcept {
  CycleStatus st;
  if (!open_) {
    st.error = BackendError::kNotOpen;
    return st;
  }
  if (values.size() != outputs_.size()) {
    st.error = BackendError::kSizeMismatch;
    return st;
  }
  for (std::size_t i = 0; i < outputs_.size(); ++i) {
    const ChannelInfo& ch = outputs_[i];
    double v = values[i];
    if (!std::isfinite(v)) {
      saturating_increment(st.outputs_rejected);
      v = applied_[i];
    } else if (!ch.range.contains(v)) {
      saturating_increment(st.outputs_clamped);
      v = ch.range.clamp(v);
    }
    next_[i] = v;
  }
  faults_->apply_outputs(k_, next_, applied_);
  for (std::size_t i = 0; i < outputs_.size(); ++i) {
    applied_[i] = next_[i];
    next_[i] = outputs_[i].scaling.to_raw(next_[i]);
  }
  const std::span<const double> raw(next_);
  for (auto& d : devices_) d->advance(raw.subspan(d->out_offset, d->out_count));
  ++k_;
  measure();
  return st;
}

// --- options ----------------------------------------------------------------------------------

namespace {

SensorSpec read_sensor(const OptionReader& r, const SensorSpec& d) {
  const OptionReader s = r.child("sensor");
  SensorSpec o = d;
  o.raw_per_si = s.number("raw-per-si", d.raw_per_si);
  o.raw_min = s.number("raw-min", d.raw_min);
  o.raw_max = s.number("raw-max", d.raw_max);
  o.adc_bits = static_cast<int>(s.integer("adc-bits", d.adc_bits, 0, 32));
  o.noise_density = s.non_negative("noise-density", d.noise_density);
  return o;
}

FsmSpec read_fsm(const OptionReader& r) {
  FsmSpec o;
  o.axis.K = r.positive("gain", o.axis.K);
  o.axis.w0_rad_s = r.positive("w0-rad-s", o.axis.w0_rad_s);
  o.axis.zeta = r.non_negative("zeta", o.axis.zeta);
  o.axis.delay_s = r.non_negative("delay-s", o.axis.delay_s);
  o.axis.mass_factor = r.positive("mass-factor", o.axis.mass_factor);
  o.current_limit_a = r.positive("current-limit-a", o.current_limit_a);
  o.sensor = read_sensor(r, o.sensor);
  return o;
}

PiezoStageSpec read_piezo(const OptionReader& r) {
  PiezoStageSpec o;
  // modes: [[sigma2, a1, w2], ...] as under the controller, in SI: sigma2 in m/V, from the DAQ
  // voltage to the displacement. The model keeps eq (15)'s form, whose output is the sensor
  // voltage: sigma2 [V/V] = sigma2 [m/V] * model_output_v_per_m (2e5 V/m: 51.2 -> 1.024e7).
  for (const char* removed : {"model_output_v_per_m", "model-output-v-per-m"}) {
    if (r.has(removed))
      throw OptionError(
          r.full_key(removed),
          std::string("\"") + removed +
              "\" is not allowed (removed: modes are in m/V, no sensor-volt scale enters)");
  }
  const std::size_t nm = r.list_size("modes");
  if (nm > 0) {
    o.modes.clear();
    for (std::size_t j = 0; j < nm; ++j) {
      const std::string mode = "modes[" + std::to_string(j) + "]";
      if (r.has_child(mode))
        throw OptionError(
            r.full_key(mode),
            "a map of sigma2, a1, w2 is not allowed (a mode is [sigma2, a1, w2] "
            "as under the controller, sigma2 in m/V: eq (15)'s sigma^2 times 5e-6 m/V)");
      if (!r.has(mode + "[0]") || !r.has(mode + "[1]") || !r.has(mode + "[2]") ||
          r.has(mode + "[3]"))
        throw OptionError(
            r.full_key(mode),
            "is not allowed (a mode is [sigma2, a1, w2]: sigma2 in m/V, a1 = 2 zeta w in rad/s, "
            "w2 = w^2 in rad^2/s^2)");
      o.modes.push_back({r.positive(mode + "[0]", 0.0) * o.model_output_v_per_m,
                         r.non_negative(mode + "[1]", 0.0), r.positive(mode + "[2]", 0.0)});
    }
  }
  o.tau_fix_s = r.non_negative("tau-fix-s", o.tau_fix_s);
  o.coupling = r.in_range("coupling", o.coupling, -0.999, 0.999);
  o.daq_range_v = r.positive("daq-range-v", o.daq_range_v);
  o.stroke_m = r.positive("stroke-m", o.stroke_m);
  const OptionReader a = r.child("amplifier");
  o.amplifier.gain = a.positive("gain", o.amplifier.gain);
  o.amplifier.bias_v = a.number("bias-v", o.amplifier.bias_v);
  o.amplifier.min_v = a.number("min-v", o.amplifier.min_v);
  o.amplifier.max_v = a.number("max-v", o.amplifier.max_v);
  const OptionReader h = r.child("hysteresis");
  o.hysteresis.enabled = h.boolean("enabled", o.hysteresis.enabled);
  o.hysteresis.alpha = h.positive("alpha", o.hysteresis.alpha);
  o.hysteresis.beta_per_v = h.number("beta-per-v", o.hysteresis.beta_per_v);
  o.hysteresis.gamma_per_v = h.number("gamma-per-v", o.hysteresis.gamma_per_v);
  const OptionReader c = r.child("creep");
  o.creep.enabled = c.boolean("enabled", o.creep.enabled);
  o.creep.gain = c.non_negative("gain", o.creep.gain);
  o.creep.time_constant_s = c.positive("time-constant-s", o.creep.time_constant_s);
  o.sensor = read_sensor(r, o.sensor);
  return o;
}

RigidLinkSpec read_link(const OptionReader& r) {
  RigidLinkSpec o;
  o.J_kg_m2 = r.positive("inertia-kg-m2", o.J_kg_m2);
  o.viscous_n_m_s = r.non_negative("viscous-n-m-s", o.viscous_n_m_s);
  o.coulomb_n_m = r.non_negative("coulomb-n-m", o.coulomb_n_m);
  // Fs defaults to Fc, whatever Fc was set to.
  o.static_n_m = r.non_negative("static-n-m", o.coulomb_n_m);
  o.delay_s = r.non_negative("delay-s", o.delay_s);
  o.torque_limit_n_m = r.positive("torque-limit-n-m", o.torque_limit_n_m);
  o.sensor = read_sensor(r, o.sensor);
  return o;
}

PointMassSpec read_mass(const OptionReader& r) {
  PointMassSpec o;
  o.mass_kg = r.positive("mass-kg", o.mass_kg);
  o.delay_s = r.non_negative("delay-s", o.delay_s);
  o.force_limit_n = r.positive("force-limit-n", o.force_limit_n);
  o.sensor = read_sensor(r, o.sensor);
  return o;
}

}  // namespace

SimConfig sim_config_from_options(const Options& options) {
  const OptionReader r(options);
  SimConfig c;
  c.seed = r.unsigned_integer("seed", c.seed);
  const std::size_t np = r.list_size("plants");
  for (std::size_t i = 0; i < np; ++i) {
    const OptionReader p = r.element("plants", i);
    if (!p.has("kind"))
      throw OptionError(p.full_key("kind"), "missing (fsm, piezo-xy, link or mass)");
    const std::string kind = p.choice("kind", "", {"fsm", "piezo-xy", "link", "mass"});
    SimPlantSpec s;
    if (kind == "fsm") {
      s = {p.string("name", "fsm"), read_fsm(p)};
    } else if (kind == "piezo-xy") {
      s = {p.string("name", "stage"), read_piezo(p)};
    } else if (kind == "link") {
      s = {p.string("name", "link"), read_link(p)};
    } else {
      s = {p.string("name", "mass"), read_mass(p)};
    }
    c.plants.push_back(std::move(s));
  }
  const std::size_t nf = r.list_size("faults");
  for (std::size_t i = 0; i < nf; ++i) {
    const OptionReader f = r.element("faults", i);
    FaultSpec s;
    if (!f.has("kind"))
      throw OptionError(f.full_key("kind"),
                        "missing (dropout, stuck, nan, noise-burst, saturation or slow-cycle)");
    const auto k = fault_kind_from_string(f.choice(
        "kind", "", {"dropout", "stuck", "nan", "noise-burst", "saturation", "slow-cycle"}));
    s.kind = *k;  // every choice is a kind
    s.channel =
        s.kind == FaultKind::kSlowCycle ? f.string("channel", "") : f.required_string("channel");
    s.t_start_s = f.non_negative("t-start-s", 0.0);
    s.t_end_s = f.has("t-end-s") ? f.number("t-end-s", 0.0) : s.t_end_s;
    s.parameter = f.number("parameter", 0.0);
    c.faults.push_back(std::move(s));
  }
  // Keys renamed beyond '_' -> '-' (kebab-case, options.hpp); the others need no entry.
  r.finish({{"K", "gain"}, {"J_kg_m2", "inertia-kg-m2"}});
  return c;
}

std::unique_ptr<Backend> make_sim_backend(const Options& options, const BackendContext& context) {
  return std::make_unique<SimBackend>(sim_config_from_options(options), context.sample_period_s);
}

}  // namespace nanoloop::hal
