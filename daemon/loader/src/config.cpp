#include "nanoloop/daemon/config.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include "nanoloop/controllers/state_space.hpp"
#include "nanoloop/daemon/controller_params.hpp"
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
    return (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.';
  });
  if (s.empty() || s.size() > kMaxNameLength || !plain)
    n.fail(fmt::format("'{}' is not allowed (1 to {} characters of A-Z a-z 0-9 _ - .)",
                       s.size() > kMaxNameLength
                           ? s.substr(0, 16) + fmt::format("... ({} characters)", s.size())
                           : s,
                       kMaxNameLength));
  return s;
}

std::vector<c::Complex> read_poles(const YamlNode& n) {
  std::vector<c::Complex> poles;
  for (const YamlNode& q : n.sequence()) {
    const std::vector<YamlNode> v = q.sequence();
    if (v.size() != 2) q.fail("a pole is [re, im] in rad/s");
    poles.emplace_back(v[0].number(), v[1].number());
  }
  return poles;
}

double read_number(const YamlNode& n, Constraint k) {
  switch (k) {
    case Constraint::kPositive:
      return n.positive();
    case Constraint::kNonNegative:
      return n.non_negative();
    case Constraint::kAny:
      break;
  }
  return n.number();
}

// One row of the parameter table (controller_params.hpp) read into the spec.
void read_param(const YamlNode& n, const ControllerParam& p, ControllerSpec& spec) {
  const std::optional<YamlNode> v =
      p.required ? std::optional(n.required(std::string(p.key))) : n.optional(std::string(p.key));
  if (!v) return;
  const ParamRef ref = p.ref(spec);
  switch (p.kind) {
    case ParamKind::kNumber:
      *std::get<double*>(ref) = read_number(*v, p.constraint);
      break;
    case ParamKind::kFlag:
      *std::get<bool*>(ref) = v->boolean();
      break;
    case ParamKind::kModes:
      *std::get<std::vector<c::Mode>*>(ref) = read_modes(*v);
      break;
    case ParamKind::kPoles:
      *std::get<std::vector<c::Complex>*>(ref) = read_poles(*v);
      break;
  }
}

ControllerSpec read_controller(const YamlNode& n) {
  const ControllerMethod& method = *find_method(n.required("method").choice(method_names()));
  ControllerSpec spec = method.make();
  for (const ControllerParam& p : common_params()) read_param(n, p, spec);
  for (const ControllerParam& p : method.params) read_param(n, p, spec);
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
    throw ConfigError(
        fmt::format("{}:{}: backend.options.{}: has no value", n.file(), y.Mark().line + 1, key));
  }
}

// `filters:` a list of {notch: {f-hz, depth-db, width-hz}}, {notch: auto} and
// {low-pass: {f-hz, zeta}} (README "Notch and low-pass filters").
std::vector<FilterEntry> read_filters(const YamlNode& n, double rate_hz) {
  constexpr std::size_t kMaxFilters = 5;  // each adds order 2; the runtime holds 12
  const std::vector<YamlNode> items = n.sequence();
  if (items.size() > kMaxFilters)
    n.fail(fmt::format("{} sections is not allowed (at most {})", items.size(), kMaxFilters));
  std::vector<FilterEntry> out;
  for (const YamlNode& item : items) {
    if (!item.is_map())
      item.fail(
          "must be a mapping with one key: notch: {f-hz, depth-db, width-hz}, notch: auto, or "
          "low-pass: {f-hz, zeta}");
    const std::optional<YamlNode> notch = item.optional("notch");
    const std::optional<YamlNode> low_pass = item.optional("low-pass");
    item.finish();
    if (notch.has_value() == low_pass.has_value())
      item.fail("must have exactly one of notch or low-pass");
    FilterEntry e;
    if (notch && !notch->is_map()) {
      if (notch->string() != "auto")
        notch->fail(
            fmt::format("'{}' is not allowed (auto, or a mapping {{f-hz, depth-db, width-hz}})",
                        notch->string()));
      e.auto_notch = true;
    } else if (notch) {
      e.section = controllers::FilterSection::notch(notch->required("f-hz").number(),
                                                    notch->required("depth-db").number(),
                                                    notch->required("width-hz").number());
      notch->finish();
    } else {
      e.section = controllers::FilterSection::low_pass(low_pass->required("f-hz").number());
      if (auto z = low_pass->optional("zeta")) e.section.zeta = z->number();
      low_pass->finish();
    }
    if (!e.auto_notch) {
      try {
        controllers::validate(e.section, 1.0 / rate_hz, notch ? "notch" : "low-pass");
      } catch (const std::invalid_argument& err) {
        item.fail(err.what());
      }
    }
    out.push_back(e);
  }
  return out;
}

// `feedforward: {kind: learning|inversion|none, cutoff-hz, gain, fade-time}` (config.hpp,
// FeedforwardConfig).
FeedforwardConfig read_feedforward(const YamlNode& n, double rate_hz) {
  if (!n.is_map()) n.fail("expected a map: {kind: learning|inversion|none, cutoff-hz: F, gain: A}");
  FeedforwardConfig f;
  f.line = n.line();
  const YamlNode kind = n.required("kind");
  const std::string k = kind.choice({"learning", "inversion", "none"});
  f.kind = k == "learning"    ? FeedforwardConfig::Kind::kLearning
           : k == "inversion" ? FeedforwardConfig::Kind::kInversion
                              : FeedforwardConfig::Kind::kNone;
  // Checked whatever the kind, so `kind: none` can keep a learning's settings switched off.
  const std::optional<YamlNode> fc = f.kind != FeedforwardConfig::Kind::kNone
                                         ? std::optional<YamlNode>(n.required("cutoff-hz"))
                                         : n.optional("cutoff-hz");
  if (fc) {
    f.cutoff_hz = fc->number();
    if (!(f.cutoff_hz > 0.0 && f.cutoff_hz <= 0.5 * rate_hz))
      fc->fail(fmt::format("{} is not allowed (0 < cutoff-hz <= {:g}, half the loop rate)",
                           f.cutoff_hz, 0.5 * rate_hz));
  }
  if (auto g = n.optional("gain")) {
    if (f.kind == FeedforwardConfig::Kind::kInversion)
      g->fail(
          fmt::format("{} is not allowed with kind: inversion (gain is the learning law's; "
                      "inversion takes cutoff-hz only)",
                      g->number()));
    f.gain = g->number();
    if (!(f.gain > 0.0 && f.gain <= 1.0))
      g->fail(fmt::format("{} is not allowed (0 < gain <= 1)", f.gain));
  }
  // Any kind: a table can reach the loop from a client whatever the config's kind says.
  if (auto t = n.optional("fade-time")) {
    f.fade_s = t->number();
    if (!(f.fade_s >= 0.0 && f.fade_s <= kMaxFeedforwardFade_s))
      t->fail(
          fmt::format("{} is not allowed (0 <= fade-time <= {:g} s; 0: a dropped table stops "
                      "at once)",
                      f.fade_s, kMaxFeedforwardFade_s));
  }
  n.finish();
  return f;
}

AxisConfig read_axis(const YamlNode& n, double rate_hz) {
  AxisConfig a;
  a.line = n.line();
  a.name = read_name(n.required("name"));
  if (a.name == "all")
    n.required("name").fail("'all' is not allowed (it means every axis in commands: `arm all`)");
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
      s->fail(
          fmt::format("{} is not allowed (> 0, at most {:g}: the width of limits.reference per "
                      "cycle; leave slew out for no limit)",
                      a.limits.slew_per_s, span * rate_hz));
  }
  const auto [omin, omax] = lim.required("output").interval(kMaxLimit);
  a.output = {omin, omax};
  // Required and never off: the trip that catches a runaway loop. Wider than the reference
  // range it would trip only outside that range.
  const YamlNode fe = lim.required("following-error");
  a.following_error_max = fe.number();
  if (!(a.following_error_max > 0.0 && a.following_error_max <= span))
    fe.fail(
        fmt::format("{} is not allowed (0 < following-error <= {:g}, the width of "
                    "limits.reference; it cannot be switched off)",
                    a.following_error_max, span));
  if (auto s = lim.optional("saturation-time"))
    a.saturation_max_s = s->in_range(0.0, kMaxSaturationTime_s);
  // A sensor that is not read for longer than 0.1 s leaves the loop without feedback.
  const long max_stale = std::max(1L, static_cast<long>(std::floor(kMaxStaleTime_s * rate_hz)));
  if (auto s = lim.optional("stale-cycles"))
    a.stale_max_cycles = static_cast<int>(s->integer(0, max_stale));
  if (auto p = lim.optional("plausibility")) {
    if (!p->is_map())
      p->fail("expected a map: {bound: <innovation limit in the sensor's unit>, cycles: <N>}");
    a.plausibility_line = p->line();
    a.plausibility_bound = p->required("bound").positive();
    if (a.plausibility_bound > kMaxLimit)
      p->required("bound").fail(
          fmt::format("{} is not allowed (0 < bound <= {:g})", a.plausibility_bound, kMaxLimit));
    a.plausibility_cycles = static_cast<int>(p->required("cycles").integer(1, 10000));
    p->finish();
  }
  lim.finish();
  const YamlNode safe = n.required("safe-output");
  a.safe_output = safe.number();
  if (a.safe_output < omin || a.safe_output > omax)
    safe.fail(fmt::format("{} is not allowed (inside limits.output [{}, {}])", a.safe_output, omin,
                          omax));
  const std::optional<YamlNode> filters = n.optional("filters");
  if (filters) a.filters = read_filters(*filters, rate_hz);
  if (auto ff = n.optional("feedforward")) a.feedforward = read_feedforward(*ff, rate_hz);
  n.finish();
  // Design and discretize now, so a config that loads is a config that runs.
  try {
    a.design = design_controller(a.controller);
  } catch (const std::invalid_argument& e) {
    ctl.fail(fmt::format("{} design: {}", a.controller.method(), e.what()));
  }
  try {
    a.filter_sections = resolve_filters(a.filters, a.design, 1.0 / rate_hz);
  } catch (const std::invalid_argument& e) {
    if (filters) filters->fail(e.what());
    throw;
  }
  try {
    a.coefficients =
        discretize_controller(a.controller, a.design, 1.0 / rate_hz, a.output, a.filter_sections);
  } catch (const std::invalid_argument& e) {
    if (filters)
      filters->fail(fmt::format("with the {} controller: {}", a.controller.method(), e.what()));
    ctl.fail(fmt::format("{} design: {}", a.controller.method(), e.what()));
  }
  return a;
}

// `dds: security:` either `dir: D` (an identity directory of `nanoloop security add`) or the six
// files by name; relative paths are relative to the config file's folder.
void read_security(const YamlNode& n, DdsConfig& dds) {
  namespace fs = std::filesystem;
  if (!n.is_map())
    n.fail(
        "expected a map: {dir: DIR} or identity-ca, certificate, private-key, permissions-ca, "
        "governance, permissions");
  const fs::path base = fs::path(n.file()).parent_path();
  auto path = [&](const YamlNode& v) {
    const fs::path p(v.string());
    return (p.is_absolute() || base.empty() ? p : base / p).lexically_normal().string();
  };
  struct Key {
    const char* key;
    std::string security::SecurityFiles::*field;
  };
  static constexpr Key kKeys[] = {{"identity-ca", &security::SecurityFiles::identity_ca},
                                  {"certificate", &security::SecurityFiles::certificate},
                                  {"private-key", &security::SecurityFiles::private_key},
                                  {"permissions-ca", &security::SecurityFiles::permissions_ca},
                                  {"governance", &security::SecurityFiles::governance},
                                  {"permissions", &security::SecurityFiles::permissions}};
  std::map<std::string, YamlNode> where;
  if (auto d = n.optional("dir")) {
    dds.security = security::files_in(path(*d));
    for (const Key& k : kKeys) where.emplace(k.key, *d);
    for (const Key& k : kKeys)
      if (n.has(k.key))
        n.required(k.key).fail("is not allowed with dir: (dir names all six files)");
  } else {
    for (const Key& k : kKeys) {
      const YamlNode v = n.required(k.key);
      dds.security.*k.field = path(v);
      where.emplace(k.key, v);
    }
  }
  n.finish();
  for (const security::FileProblem& p : security::check_files(dds.security)) {
    const YamlNode& at = where.at(p.key);
    at.fail(fmt::format("{}{}: {}", at.path().ends_with(".dir") ? p.key + " " : std::string(),
                        p.path, p.problem));
  }
  dds.secure = true;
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
      r.wait =
          p->choice({"sleep", "hybrid"}) == "sleep" ? rt::WaitMode::kSleep : rt::WaitMode::kHybrid;
    if (auto p = rt->optional("spin-us")) r.spin_us = p->in_range(0.0, 1e6 / cfg.rate_hz);
    if (auto p = rt->optional("without-privilege"))
      r.best_effort = p->choice({"refuse", "best-effort"}) == "best-effort";
    if (auto p = rt->optional("overrun-policy"))
      r.overrun_policy = p->choice({"catch-up", "skip"}) == "skip" ? rt::OverrunPolicy::kSkip
                                                                   : rt::OverrunPolicy::kCatchUp;
    if (auto p = rt->optional("max-consecutive-overruns"))
      r.max_consecutive_overruns = static_cast<int>(p->integer(1, 1000000));
    rt->finish();
  }
  // The default spin fits any rate (at most one period); a hybrid wait without spin is a sleep.
  cfg.realtime.spin_us = std::min(cfg.realtime.spin_us, 1e6 / cfg.rate_hz);
  if (cfg.realtime.wait == rt::WaitMode::kHybrid && !(cfg.realtime.spin_us > 0.0))
    cfg.realtime.wait = rt::WaitMode::kSleep;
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
        a.required("name").fail(
            fmt::format("axis '{}' is defined twice (also at line {})", ax.name, other.line));
      // Two axes on one actuator: the later write wins every cycle, the other axis never moves
      // and its integrator winds up against a plant it does not drive.
      if (other.actuator == ax.actuator)
        a.required("actuator")
            .fail(fmt::format("'{}' is not allowed (axis '{}' at line {} writes it already: one "
                              "axis per actuator)",
                              ax.actuator, other.name, other.actuator_line));
    }
    cfg.axes.push_back(std::move(ax));
  }
  if (cfg.axes.empty()) axes.fail("at least one axis is needed");
  if (cfg.axes.size() > kMaxAxes)
    axes.fail(
        fmt::format("{} axes are not allowed (at most {} per daemon)", cfg.axes.size(), kMaxAxes));
  if (auto d = root.optional("dds")) {
    if (auto p = d->optional("enabled")) cfg.dds.enabled = p->boolean();
    if (auto p = d->optional("domain")) cfg.dds.domain = static_cast<int>(p->integer(0, 230));
    if (auto p = d->optional("telemetry-decimation"))
      cfg.dds.telemetry_decimation = static_cast<int>(p->integer(1, 1000000));
    if (auto p = d->optional("telemetry-batch"))
      cfg.dds.telemetry_batch = static_cast<int>(p->integer(0, 4096));
    if (auto p = d->optional("telemetry-decimated-every"))
      cfg.dds.telemetry_decimated_every = static_cast<int>(p->integer(-1, 1000000));
    if (auto p = d->optional("thread-priority")) {
      cfg.dds.thread_priority = static_cast<int>(p->integer(0, 98));
      if (cfg.dds.thread_priority >= cfg.realtime.priority)
        p->fail(
            fmt::format("{} is not allowed (below loop.realtime.priority {}: the DDS threads never "
                        "preempt the loop)",
                        cfg.dds.thread_priority, cfg.realtime.priority));
    }
    if (auto p = d->optional("security")) read_security(*p, cfg.dds);
    if (auto p = d->optional("allow-insecure")) cfg.dds.allow_insecure = p->boolean();
    d->finish();
  }
  if (auto g = root.optional("safety-gate")) {
    if (auto p = g->optional("phase-margin-deg"))
      cfg.gate.phase_margin_deg = p->in_range(0.0, 90.0);
    if (auto p = g->optional("lower-gain-margin-db"))
      cfg.gate.lower_gain_margin_db = p->in_range(0.0, 40.0);
    if (auto p = g->optional("upper-gain-margin-db"))
      cfg.gate.upper_gain_margin_db = p->in_range(0.0, 40.0);
    g->finish();
  }
  // The default stays below a loop configured at a low priority (10 under priority 5 is 4).
  if (cfg.dds.thread_priority >= cfg.realtime.priority)
    cfg.dds.thread_priority = cfg.realtime.priority - 1;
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
      throw ConfigError(fmt::format(
          "{}:{}: axes[{}].sensor: '{}' is not allowed (an input channel of the {} backend: {})",
          cfg.file, a.sensor_line, i, a.sensor, backend.kind(), channel_names(backend.inputs())));
    if (!hal::find_channel(backend.outputs(), a.actuator))
      throw ConfigError(fmt::format(
          "{}:{}: axes[{}].actuator: '{}' is not allowed (an output channel of the {} backend: {})",
          cfg.file, a.actuator_line, i, a.actuator, backend.kind(),
          channel_names(backend.outputs())));
    // A set-point the plant cannot reach is not followed: the following error trips, or the
    // sensor reads out of range. Only a warning: the limits may be meant for another plant.
    const hal::ChannelInfo& ch = backend.inputs()[*in];
    const hal::Range r = sim != nullptr ? sim->reach(*in) : ch.range;
    if (a.limits.ref_min < r.min || a.limits.ref_max > r.max)
      warnings.push_back(fmt::format(
          "{}:{}: axes[{}].limits.reference: [{:g}, {:g}] is wider than {} can reach ([{:g}, {:g}] "
          "{}{}): set-points outside that cannot be followed",
          cfg.file, a.reference_line, i, a.limits.ref_min, a.limits.ref_max, a.sensor, r.min, r.max,
          ch.unit, sim != nullptr ? " in the simulated plant" : ", the channel's range"));
  }
  return warnings;
}

LoopSetup loop_setup(const Config& cfg) {
  LoopSetup s;
  s.source = cfg.file;
  s.rate_hz = cfg.rate_hz;
  s.max_consecutive_overruns = cfg.realtime.max_consecutive_overruns;
  for (const AxisConfig& a : cfg.axes) {
    s.axes.push_back({a.name, a.sensor, a.actuator, a.coefficients, a.limits, a.safe_output,
                      a.following_error_max, a.saturation_max_s, a.stale_max_cycles});
    s.axes.back().feedforward_fade_s = a.feedforward.fade_s;
    if (a.plausibility_cycles <= 0) continue;
    const bool gated = !a.gate_plant.source.empty();
    try {
      s.axes.back().plausibility = plausibility_model(
          gated ? a.gate_plant.model : a.design.plant, cfg.period_s(), a.plausibility_bound,
          static_cast<std::uint32_t>(a.plausibility_cycles));
    } catch (const std::invalid_argument& e) {
      throw ConfigError(fmt::format(
          "{}:{}: axes.{}.limits.plausibility: {} cannot be monitored: {}", cfg.file,
          a.plausibility_line, a.name,
          gated ? a.gate_plant.source : std::string("the controller's design plant"), e.what()));
    }
  }
  return s;
}

PlausibilityModel plausibility_model(const c::TransferFunction& plant, double dt_s, double bound,
                                     std::uint32_t cycles) {
  const c::StateSpace ss = c::realize(plant.without_delay());
  if (ss.order() < 1) throw std::invalid_argument("a static gain has no dynamics to predict");
  if (static_cast<std::size_t>(ss.order()) > kMaxPlausibilityOrder)
    throw std::invalid_argument(
        fmt::format("{} states, at most {} are supported", ss.order(), kMaxPlausibilityOrder));
  if (ss.D.size() > 0 && ss.D.cwiseAbs().maxCoeff() != 0.0)
    throw std::invalid_argument(
        "the plant is not strictly proper (a direct feedthrough from output to measurement)");
  const c::DelayedZoh z = c::zoh_with_delay(ss, plant.delay_s(), dt_s);
  if (static_cast<std::size_t>(z.delay.whole_samples) > kMaxPlausibilityDelay)
    throw std::invalid_argument(fmt::format("a dead time of {} samples, at most {} are supported",
                                            z.delay.whole_samples, kMaxPlausibilityDelay));
  const Eigen::Index n = z.phi.rows();
  // Deadbeat observer, Ackermann: L = Phi^n O^-1 e_n, O = [c; c Phi; ...; c Phi^(n-1)].
  Eigen::MatrixXd obs(n, n);
  Eigen::RowVectorXd row = z.c;
  for (Eigen::Index i = 0; i < n; ++i) {
    obs.row(i) = row;
    row = row * z.phi;
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(obs);
  if (qr.rank() < n)
    throw std::invalid_argument("its discretization is not observable from the measurement");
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
    for (Eigen::Index j = 0; j < n; ++j)
      m.f[iu * kMaxPlausibilityOrder + static_cast<std::size_t>(j)] = f(i, j);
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
