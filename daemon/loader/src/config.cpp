#include "nanoloop/daemon/config.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;

namespace {

// Bounds of the safety limits (README "Configuration"): |limit| <= 1e6 in the channel's SI unit
// (a megavolt, a kilometre, a meganewton: beyond any setup nanoloop drives; 1e308 is a typo or
// an attempt at "no limit", which the limits do not have).
constexpr double kMaxLimit = 1e6;
constexpr double kMaxSaturationTime_s = 60.0;
constexpr double kMaxStaleTime_s = 0.1;

std::vector<c::Mode> read_modes(const YamlNode& n) {
  std::vector<c::Mode> modes;
  for (const YamlNode& m : n.sequence()) {
    const std::vector<YamlNode> v = m.sequence();
    if (v.size() != 3) m.fail("a mode is [sigma2, a1, w2] (paper 002 eq 2)");
    modes.push_back({v[0].number(), v[1].number(), v[2].positive()});
  }
  if (modes.empty()) n.fail("at least one mode is needed (the first is the design mode)");
  return modes;
}

// The daemon's name on DDS and the axis names: what commands, topics' keys, file names and log
// lines carry; short and plain so that none of them needs quoting.
constexpr std::size_t kMaxNameLength = 64;

std::string read_name(const YamlNode& n) {
  const std::string s = n.string();
  const bool plain = std::all_of(s.begin(), s.end(), [](char ch) {
    return (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_' || ch == '-' || ch == '.';
  });
  if (s.empty() || s.size() > kMaxNameLength || !plain)
    n.fail(fmt::format("'{}' is not allowed (1 to {} characters of A-Z a-z 0-9 _ - .)",
                       s.size() > kMaxNameLength ? s.substr(0, 16) + fmt::format("... ({} characters)", s.size()) : s,
                       kMaxNameLength));
  return s;
}

ControllerSpec read_controller(const YamlNode& n) {
  ControllerSpec spec;
  const std::string method = n.required("method").choice({"pid-alpha", "pi2d", "damping-injection", "ppf", "pvpf"});
  if (auto p = n.optional("prewarp-hz")) spec.prewarp_hz = p->non_negative();
  if (auto p = n.optional("allow-low-margin")) spec.allow_low_margin = p->boolean();
  if (method == "pid-alpha") {
    c::PidAlphaSpec s;
    s.plant.K = n.required("plant-gain").positive();
    s.plant.w0_rad_s = n.required("plant-w0").positive();
    s.plant.zeta = n.required("plant-zeta").non_negative();
    if (auto d = n.optional("delay")) s.plant.delay_s = d->non_negative();
    if (auto m = n.optional("mass-factor")) s.plant.mass_factor = m->positive();
    s.fc_hz = n.required("fc-hz").positive();
    s.alpha = n.required("alpha").number();
    if (auto t = n.optional("i-taming-hz")) s.i_taming_hz = t->non_negative();
    spec.spec = s;
  } else if (method == "pi2d") {
    c::Pi2dSpec s;
    s.modes = read_modes(n.required("modes"));
    if (auto d = n.optional("delay")) s.delay_s = d->non_negative();
    if (auto r = n.optional("radius-ratio")) s.radius_ratio = r->positive();
    if (auto i = n.optional("ignore-delay")) s.ignore_delay = i->boolean();
    if (auto p = n.optional("poles")) {
      for (const YamlNode& q : p->sequence()) {
        const std::vector<YamlNode> v = q.sequence();
        if (v.size() != 2) q.fail("a pole is [re, im] in rad/s");
        s.poles.emplace_back(v[0].number(), v[1].number());
      }
    }
    spec.spec = s;
  } else if (method == "damping-injection") {
    c::DampingInjectionSpec s;
    s.mass_kg = n.required("mass").positive();
    s.zeta = n.required("zeta").positive();
    s.A = n.required("A").positive();
    s.vmax = n.required("vmax").positive();
    s.emax = n.required("emax").positive();
    spec.spec = s;
  } else {
    c::PositiveFeedbackSpec s;
    s.kind = method == "ppf" ? c::PositiveFeedbackKind::kPpf : c::PositiveFeedbackKind::kPvpf;
    s.modes = read_modes(n.required("modes"));
    if (auto d = n.optional("delay")) s.delay_s = d->non_negative();
    s.kt = n.required("ct-gain").positive();
    if (s.kind == c::PositiveFeedbackKind::kPvpf) s.n1 = n.required("cd-n1").number();
    s.n0 = n.required("cd-n0").number();
    s.d1 = n.required("cd-d1").positive();
    s.d0 = n.required("cd-d0").positive();
    spec.spec = s;
  }
  n.finish();
  return spec;
}

void flatten(const YamlNode& n, const YAML::Node& y, const std::string& key, Config& out) {
  if (y.IsMap()) {
    for (const auto& kv : y) {
      const std::string k = kv.first.as<std::string>();
      flatten(n, kv.second, key.empty() ? k : key + "." + k, out);
    }
  } else if (y.IsSequence()) {
    for (std::size_t i = 0; i < y.size(); ++i) flatten(n, y[i], fmt::format("{}[{}]", key, i), out);
  } else if (y.IsScalar()) {
    out.backend_options.set(key, y.Scalar());
    out.backend_option_lines[key] = fmt::format("{}:{}", n.file(), y.Mark().line + 1);
  } else {
    throw ConfigError(fmt::format("{}:{}: backend.options.{}: has no value", n.file(), y.Mark().line + 1, key));
  }
}

AxisConfig read_axis(const YamlNode& n, double rate_hz) {
  AxisConfig a;
  a.line = n.line();
  a.name = read_name(n.required("name"));
  if (a.name == "all") n.required("name").fail("'all' is not allowed (it means every axis in commands: `arm all`)");
  const YamlNode sensor = n.required("sensor");
  a.sensor = sensor.string();
  a.sensor_line = sensor.line();
  const YamlNode actuator = n.required("actuator");
  a.actuator = actuator.string();
  a.actuator_line = actuator.line();
  const YamlNode ctl = n.required("controller");
  a.controller = read_controller(ctl);
  const YamlNode lim = n.required("limits");
  const YamlNode ref = lim.required("reference");
  const auto [rmin, rmax] = ref.interval(kMaxLimit);
  a.limits.ref_min = rmin;
  a.limits.ref_max = rmax;
  a.reference_line = ref.line();
  const double span = rmax - rmin;
  if (auto s = lim.optional("slew")) {
    // A slew that crosses the whole reference range in one cycle limits nothing.
    a.limits.slew_per_s = s->positive();
    if (a.limits.slew_per_s > span * rate_hz)
      s->fail(fmt::format("{} is not allowed (> 0, at most {:g}: the width of limits.reference per cycle; leave slew out for no limit)",
                          a.limits.slew_per_s, span * rate_hz));
  }
  const auto [omin, omax] = lim.required("output").interval(kMaxLimit);
  a.output = {omin, omax};
  // Required and never off: the trip that catches a runaway loop. Wider than the reference
  // range it would trip only outside that range.
  const YamlNode fe = lim.required("following-error");
  a.following_error_max = fe.number();
  if (!(a.following_error_max > 0.0 && a.following_error_max <= span))
    fe.fail(fmt::format("{} is not allowed (0 < following-error <= {:g}, the width of limits.reference; it cannot be switched off)",
                        a.following_error_max, span));
  if (auto s = lim.optional("saturation-time")) a.saturation_max_s = s->in_range(0.0, kMaxSaturationTime_s);
  // A sensor that is not read for longer than 0.1 s leaves the loop without feedback.
  const long max_stale = std::max(1L, static_cast<long>(std::floor(kMaxStaleTime_s * rate_hz)));
  if (auto s = lim.optional("stale-cycles")) a.stale_max_cycles = static_cast<int>(s->integer(0, max_stale));
  if (auto p = lim.optional("plausibility")) {
    if (!p->is_map()) p->fail("expected a map: {bound: <innovation limit in the sensor's unit>, cycles: <N>}");
    a.plausibility_line = p->line();
    a.plausibility_bound = p->required("bound").positive();
    if (a.plausibility_bound > kMaxLimit)
      p->required("bound").fail(fmt::format("{} is not allowed (0 < bound <= {:g})", a.plausibility_bound, kMaxLimit));
    a.plausibility_cycles = static_cast<int>(p->required("cycles").integer(1, 10000));
    p->finish();
  }
  lim.finish();
  const YamlNode safe = n.required("safe-output");
  a.safe_output = safe.number();
  if (a.safe_output < omin || a.safe_output > omax)
    safe.fail(fmt::format("{} is not allowed (inside limits.output [{}, {}])", a.safe_output, omin, omax));
  n.finish();
  // Design and discretize now, so a config that loads is a config that runs.
  try {
    a.design = design_controller(a.controller);
    a.coefficients = discretize_controller(a.controller, a.design, 1.0 / rate_hz, a.output);
  } catch (const std::invalid_argument& e) {
    ctl.fail(fmt::format("{} design: {}", a.controller.method(), e.what()));
  }
  return a;
}

Config read(const YamlNode& root) {
  Config cfg;
  cfg.file = root.file();
  cfg.name = read_name(root.required("name"));
  const YamlNode loop = root.required("loop");
  cfg.rate_hz = loop.required("rate-hz").in_range(100.0, 200000.0);
  if (auto rt = loop.optional("realtime")) {
    RealtimeConfig& r = cfg.realtime;
    if (auto p = rt->optional("priority")) r.priority = static_cast<int>(p->integer(1, 99));
    if (auto p = rt->optional("cpu")) r.cpu = static_cast<int>(p->integer(-1, 1023));
    if (auto p = rt->optional("wait"))
      r.wait = p->choice({"sleep", "hybrid"}) == "sleep" ? rt::WaitMode::sleep : rt::WaitMode::hybrid;
    if (auto p = rt->optional("spin-us")) r.spin_us = p->in_range(0.0, 1e6 / cfg.rate_hz);
    if (auto p = rt->optional("without-privilege"))
      r.best_effort = p->choice({"refuse", "best-effort"}) == "best-effort";
    if (auto p = rt->optional("overrun-policy"))
      r.overrun_policy = p->choice({"catch-up", "skip"}) == "skip" ? rt::OverrunPolicy::skip : rt::OverrunPolicy::catch_up;
    if (auto p = rt->optional("max-consecutive-overruns")) r.max_consecutive_overruns = static_cast<int>(p->integer(1, 1000000));
    rt->finish();
  }
  // The default spin fits any rate (at most one period); a hybrid wait without spin is a sleep.
  cfg.realtime.spin_us = std::min(cfg.realtime.spin_us, 1e6 / cfg.rate_hz);
  if (cfg.realtime.wait == rt::WaitMode::hybrid && !(cfg.realtime.spin_us > 0.0)) cfg.realtime.wait = rt::WaitMode::sleep;
  loop.finish();
  const YamlNode backend = root.required("backend");
  cfg.backend_type = backend.required("type").string();
  if (auto o = backend.optional("options")) {
    if (!o->is_map()) o->fail("expected a map of backend options");
    flatten(*o, o->raw(), "", cfg);
  }
  backend.finish();
  const YamlNode axes = root.required("axes");
  for (const YamlNode& a : axes.sequence()) {
    AxisConfig ax = read_axis(a, cfg.rate_hz);
    for (const AxisConfig& other : cfg.axes) {
      if (other.name == ax.name)
        a.required("name").fail(fmt::format("axis '{}' is defined twice (also at line {})", ax.name, other.line));
      // Two axes on one actuator: the later write wins every cycle, the other axis never moves
      // and its integrator winds up against a plant it does not drive.
      if (other.actuator == ax.actuator)
        a.required("actuator").fail(fmt::format("'{}' is not allowed (axis '{}' at line {} writes it already: one axis per actuator)",
                                                ax.actuator, other.name, other.actuator_line));
    }
    cfg.axes.push_back(std::move(ax));
  }
  if (cfg.axes.empty()) axes.fail("at least one axis is needed");
  if (cfg.axes.size() > kMaxAxes)
    axes.fail(fmt::format("{} axes are not allowed (at most {} per daemon)", cfg.axes.size(), kMaxAxes));
  if (auto d = root.optional("dds")) {
    if (auto p = d->optional("enabled")) cfg.dds.enabled = p->boolean();
    if (auto p = d->optional("domain")) cfg.dds.domain = static_cast<int>(p->integer(0, 230));
    if (auto p = d->optional("telemetry-decimation")) cfg.dds.telemetry_decimation = static_cast<int>(p->integer(1, 1000000));
    if (auto p = d->optional("telemetry-batch")) cfg.dds.telemetry_batch = static_cast<int>(p->integer(0, 100000));
    if (auto p = d->optional("thread-priority")) {
      cfg.dds.thread_priority = static_cast<int>(p->integer(0, 98));
      if (cfg.dds.thread_priority >= cfg.realtime.priority)
        p->fail(fmt::format("{} is not allowed (below loop.realtime.priority {}: the DDS threads never preempt the loop)",
                            cfg.dds.thread_priority, cfg.realtime.priority));
    }
    d->finish();
  }
  if (auto g = root.optional("safety-gate")) {
    if (auto p = g->optional("phase-margin-deg")) cfg.gate.phase_margin_deg = p->in_range(0.0, 90.0);
    if (auto p = g->optional("lower-gain-margin-db")) cfg.gate.lower_gain_margin_db = p->in_range(0.0, 40.0);
    if (auto p = g->optional("upper-gain-margin-db")) cfg.gate.upper_gain_margin_db = p->in_range(0.0, 40.0);
    g->finish();
  }
  // The default stays below a loop configured at a low priority (10 under priority 5 is 4).
  if (cfg.dds.thread_priority >= cfg.realtime.priority) cfg.dds.thread_priority = cfg.realtime.priority - 1;
  root.finish();
  return cfg;
}

}  // namespace

const AxisConfig* Config::find_axis(const std::string& n) const noexcept {
  for (const AxisConfig& a : axes)
    if (a.name == n) return &a;
  return nullptr;
}

Config load_config(const std::string& file) { return read(YamlNode::load_file(file)); }

ControllerSpec read_controller_text(const std::string& text, const std::string& name) {
  const YamlNode n = YamlNode::load_string(text, name);
  if (!n.is_map()) n.fail("a controller is a mapping with method: and its design keys");
  ControllerSpec spec = read_controller(n);
  try {
    (void)design_controller(spec);
  } catch (const std::invalid_argument& e) {
    n.fail(fmt::format("{} design: {}", spec.method(), e.what()));
  }
  return spec;
}

Config load_config_text(const std::string& text, const std::string& name) {
  return read(YamlNode::load_string(text, name));
}

namespace {
std::string channel_names(std::span<const hal::ChannelInfo> channels) {
  std::vector<std::string> names;
  for (const hal::ChannelInfo& c : channels) names.push_back(c.name);
  return names.empty() ? std::string("none") : fmt::format("{}", fmt::join(names, ", "));
}
}  // namespace

std::vector<std::string> check_backend(const Config& cfg, const hal::Backend& backend) {
  std::vector<std::string> warnings;
  const auto* sim = dynamic_cast<const hal::SimBackend*>(&backend);
  for (std::size_t i = 0; i < cfg.axes.size(); ++i) {
    const AxisConfig& a = cfg.axes[i];
    const auto in = hal::find_channel(backend.inputs(), a.sensor);
    if (!in)
      throw ConfigError(fmt::format("{}:{}: axes[{}].sensor: '{}' is not allowed (an input channel of the {} backend: {})",
                                    cfg.file, a.sensor_line, i, a.sensor, backend.kind(), channel_names(backend.inputs())));
    if (!hal::find_channel(backend.outputs(), a.actuator))
      throw ConfigError(fmt::format("{}:{}: axes[{}].actuator: '{}' is not allowed (an output channel of the {} backend: {})",
                                    cfg.file, a.actuator_line, i, a.actuator, backend.kind(), channel_names(backend.outputs())));
    // A set-point the plant cannot reach is not followed: the following error trips, or the
    // sensor reads out of range. Only a warning: the limits may be meant for another plant.
    const hal::ChannelInfo& ch = backend.inputs()[*in];
    const hal::Range r = sim != nullptr ? sim->reach(*in) : ch.range;
    if (a.limits.ref_min < r.min || a.limits.ref_max > r.max)
      warnings.push_back(fmt::format(
          "{}:{}: axes[{}].limits.reference: [{:g}, {:g}] is wider than {} can reach ([{:g}, {:g}] {}{}): set-points outside that cannot be followed",
          cfg.file, a.reference_line, i, a.limits.ref_min, a.limits.ref_max, a.sensor, r.min, r.max, ch.unit,
          sim != nullptr ? " in the simulated plant" : ", the channel's range"));
  }
  return warnings;
}

LoopSetup loop_setup(const Config& cfg) {
  LoopSetup s;
  s.source = cfg.file;
  s.rate_hz = cfg.rate_hz;
  s.max_consecutive_overruns = cfg.realtime.max_consecutive_overruns;
  for (const AxisConfig& a : cfg.axes) {
    s.axes.push_back({a.name, a.sensor, a.actuator, a.coefficients, a.limits, a.safe_output, a.following_error_max,
                      a.saturation_max_s, a.stale_max_cycles});
    if (a.plausibility_cycles <= 0) continue;
    const bool gated = !a.gate_plant.source.empty();
    try {
      s.axes.back().plausibility =
          plausibility_model(gated ? a.gate_plant.model : a.design.plant, cfg.period_s(), a.plausibility_bound,
                             static_cast<std::uint32_t>(a.plausibility_cycles));
    } catch (const std::invalid_argument& e) {
      throw ConfigError(fmt::format("{}:{}: axes.{}.limits.plausibility: {} cannot be monitored: {}", cfg.file,
                                    a.plausibility_line, a.name,
                                    gated ? a.gate_plant.source : std::string("the controller's design plant"), e.what()));
    }
  }
  return s;
}

PlausibilityModel plausibility_model(const c::TransferFunction& plant, double dt_s, double bound, std::uint32_t cycles) {
  const c::StateSpace ss = c::realize(plant.without_delay());
  if (ss.order() < 1) throw std::invalid_argument("a static gain has no dynamics to predict");
  if (static_cast<std::size_t>(ss.order()) > kMaxPlausibilityOrder)
    throw std::invalid_argument(fmt::format("{} states, at most {} are supported", ss.order(), kMaxPlausibilityOrder));
  if (ss.D.size() > 0 && ss.D.cwiseAbs().maxCoeff() != 0.0)
    throw std::invalid_argument("the plant is not strictly proper (a direct feedthrough from output to measurement)");
  const c::DelayedZoh z = c::zoh_with_delay(ss, plant.delay_s(), dt_s);
  if (static_cast<std::size_t>(z.delay.whole_samples) > kMaxPlausibilityDelay)
    throw std::invalid_argument(fmt::format("a dead time of {} samples, at most {} are supported", z.delay.whole_samples,
                                            kMaxPlausibilityDelay));
  const Eigen::Index n = z.phi.rows();
  // Deadbeat observer, Ackermann: L = Phi^n O^-1 e_n, O = [c; c Phi; ...; c Phi^(n-1)].
  Eigen::MatrixXd obs(n, n);
  Eigen::RowVectorXd row = z.c;
  for (Eigen::Index i = 0; i < n; ++i) {
    obs.row(i) = row;
    row = row * z.phi;
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(obs);
  if (qr.rank() < n) throw std::invalid_argument("its discretization is not observable from the measurement");
  Eigen::VectorXd en = Eigen::VectorXd::Zero(n);
  en(n - 1) = 1.0;
  Eigen::MatrixXd phin = Eigen::MatrixXd::Identity(n, n);
  for (Eigen::Index i = 0; i < n; ++i) phin = phin * z.phi;
  const Eigen::VectorXd l = phin * qr.solve(en);
  const Eigen::MatrixXd f = z.phi - l * z.c;
  PlausibilityModel m;
  m.order = static_cast<std::size_t>(n);
  m.delay = static_cast<std::size_t>(z.delay.whole_samples);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto iu = static_cast<std::size_t>(i);
    m.l[iu] = l(i);
    m.gamma0[iu] = z.gamma0(i);
    m.gamma1[iu] = z.gamma1(i);
    m.c[iu] = z.c(i);
    for (Eigen::Index j = 0; j < n; ++j) m.f[iu * kMaxPlausibilityOrder + static_cast<std::size_t>(j)] = f(i, j);
  }
  // e[k] = v[k] - sum_j h_j v[k-j], h_j = c F^(j-1) L (plausibility.hpp).
  double sum = 1.0;
  Eigen::VectorXd fl = l;
  for (Eigen::Index j = 0; j < n; ++j) {
    const double h = z.c.dot(fl);
    sum += h * h;
    fl = f * fl;
  }
  m.noise_gain = std::sqrt(sum);
  m.bound = bound;
  m.cycles = cycles;
  return m;
}

void rethrow_option_error(const Config& cfg, const hal::OptionError& e) {
  // The key itself, or for a map or list a backend checks as a whole ("plants[0].modes[1]"), its
  // first entry.
  auto it = cfg.backend_option_lines.find(e.key());
  if (it == cfg.backend_option_lines.end()) {
    it = cfg.backend_option_lines.lower_bound(e.key());
    const bool inside = it != cfg.backend_option_lines.end() && it->first.size() > e.key().size() &&
                        it->first.compare(0, e.key().size(), e.key()) == 0 &&
                        (it->first[e.key().size()] == '.' || it->first[e.key().size()] == '[');
    if (!inside) it = cfg.backend_option_lines.end();
  }
  const std::string where = it != cfg.backend_option_lines.end() ? it->second : cfg.file;
  throw ConfigError(fmt::format("{}: backend.options.{}", where, e.what()));
}

}  // namespace nanoloop::daemon
