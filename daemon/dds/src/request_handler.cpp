#include "nanoloop/daemon/dds/request_handler.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <cstring>
#include <ctime>
#include <utility>

#include "nanoloop/daemon/backends.hpp"
#include "nanoloop/daemon/controller_params.hpp"
#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon::dds {

namespace c = nanoloop::controllers;

namespace {

std::string str_of(const char* s) { return s != nullptr ? std::string(s) : std::string(); }

bool blank(const std::string& s) { return s.find_first_not_of(" \t") == std::string::npos; }

std::string state_text(const CycleRecord& r, std::size_t i) {
  const AxisRecord& a = r.axes[i];
  if (a.state == AxisState::kFault) return fmt::format("in FAULT ({})", to_string(a.cause));
  return std::string(to_string(a.state));
}

[[noreturn]] void reject(ReplyCode code, const std::string& message) {
  throw Rejection(code, message);
}

std::string not_running(const char* what, const std::string& axis, const CycleRecord& r,
                        std::size_t i) {
  const bool fault = r.axes[i].state == AxisState::kFault;
  return fmt::format("{} {}: the axis is {}, RUNNING is needed ({})", what, axis, state_text(r, i),
                     fault ? "reset, then arm" : "arm it first");
}

std::string axis_names(const Config& c) {
  std::vector<std::string_view> names;
  for (const AxisConfig& a : c.axes) names.emplace_back(a.name);
  return fmt::format("{}", fmt::join(names, ", "));
}

std::string limits_text(const AxisLimits& l) {
  return fmt::format("[{}, {}]", l.ref_min, l.ref_max);
}

// ---- tune: the config file's controller keys (controller_params.hpp), applied to a copy of the
// axis's spec ----------------------------------------------------------------------------------
void apply_tune(ControllerSpec& spec, const std::string& what, const KeyValue& kv) {
  const std::string method = spec.method();
  const ControllerParam* p = find_tune_param(method, kv.key);
  if (p == nullptr)
    throw Rejection(ReplyCode::kBadTune,
                    fmt::format("{}: '{}' is not a {} parameter (allowed: {})", what, kv.key,
                                method, fmt::join(tune_keys(method), ", ")));
  const ParamRef ref = p->ref(spec);
  if (p->kind == ParamKind::kFlag) {
    const std::optional<bool> b = hal::parse_bool(kv.value);
    if (!b)
      throw Rejection(
          ReplyCode::kMalformed,
          fmt::format("{}: {} '{}' is not allowed (true or false)", what, kv.key, kv.value));
    *std::get<bool*>(ref) = *b;
    return;
  }
  const double v = parse_number(kv.value, fmt::format("{}: {}", what, kv.key));
  if (!satisfies(p->constraint, v))
    throw Rejection(ReplyCode::kBadTune, fmt::format("{}: {} {} is not allowed ({})", what, kv.key,
                                                     v, allowed_text(p->constraint)));
  *std::get<double*>(ref) = v;
}

// The range a trajectory's reference covers, from where the axis is now (trajectory.hpp shapes).
std::pair<double, double> excursion(const Trajectory& t, std::size_t component, double p0) {
  const double a = t.amplitude();
  switch (t.kind()) {
    case TrajectoryKind::kStep:
    case TrajectoryKind::kSmoothStep:
      return {std::min(p0, p0 + a), std::max(p0, p0 + a)};
    case TrajectoryKind::kRamp:
      return {std::min(p0, p0 + t.distance()), std::max(p0, p0 + t.distance())};
    case TrajectoryKind::kTriangle:
    case TrajectoryKind::kSine:
      return {p0 - std::abs(a), p0 + std::abs(a)};
    case TrajectoryKind::kCircle:
      return component == 0 ? std::pair{p0 - a, p0 + a} : std::pair{p0, p0 + 2.0 * a};
  }
  return {p0, p0};
}

}  // namespace

RequestHandler::RequestHandler(const Config& config, LatestFn latest, CommandProducer& producer,
                               std::chrono::milliseconds push_timeout)
    : config_(config),
      latest_(std::move(latest)),
      producer_(&producer),
      push_timeout_(push_timeout) {
  for (const AxisConfig& a : config_.axes) {
    limits_.push_back(a.limits);
    specs_.push_back(a.controller);
    running_.push_back({a.design, a.coefficients, a.filter_sections});
  }
  excitations_.resize(config_.axes.size());
  learner_ = std::make_unique<Learner>(config_, producer, std::string(), push_timeout);
}

bool RequestHandler::for_me(const char* daemon) {
  if (daemon != nullptr && config_.name == daemon) return true;
  other_daemon_.fetch_add(1, std::memory_order_relaxed);
  return false;
}

Outcome RequestHandler::judge(const std::function<Outcome()>& f) {
  Outcome o;
  if (stopping_.load(std::memory_order_relaxed)) {
    o = {ReplyCode::kStopping, fmt::format("nanoloopd '{}' is stopping", config_.name)};
  } else {
    try {
      o = f();
    } catch (const Rejection& r) {
      o = {r.code(), r.what()};
    }
  }
  (o.ok() ? accepted_ : rejected_).fetch_add(1, std::memory_order_relaxed);
  return o;
}

std::optional<Outcome> RequestHandler::on_setpoint(const nanoloop_msg_Setpoint& s) {
  if (!for_me(s.daemon)) return std::nullopt;
  return judge([&] { return setpoint(s); });
}
std::optional<Outcome> RequestHandler::on_trajectory(const nanoloop_msg_Trajectory& t) {
  return on_trajectory(t, nullptr);
}
std::optional<Outcome> RequestHandler::on_trajectory(const nanoloop_msg_Trajectory& t,
                                                     std::optional<DeferredCommand>* deferred) {
  if (!for_me(t.daemon)) return std::nullopt;
  if (deferred != nullptr) deferred->reset();
  if (stopping_.load(std::memory_order_relaxed)) return judge([&]() -> Outcome { return {}; });
  Outcome o;
  try {
    o = trajectory(t, deferred);
  } catch (const Rejection& r) {
    o = {r.code(), r.what()};
  }
  if (deferred != nullptr && deferred->has_value()) return std::nullopt;  // counted when run
  (o.ok() ? accepted_ : rejected_).fetch_add(1, std::memory_order_relaxed);
  return o;
}
std::optional<Outcome> RequestHandler::on_command(const nanoloop_msg_Command& c) {
  return on_command(c, nullptr);
}

std::optional<Outcome> RequestHandler::on_command(const nanoloop_msg_Command& c,
                                                  std::optional<DeferredCommand>* deferred) {
  if (!for_me(c.daemon)) return std::nullopt;
  if (deferred != nullptr) deferred->reset();
  Outcome o;
  if (stopping_.load(std::memory_order_relaxed)) return judge([&]() -> Outcome { return {}; });
  try {
    o = command(c, deferred);
  } catch (const Rejection& r) {
    o = {r.code(), r.what()};
  }
  if (deferred != nullptr && deferred->has_value()) return std::nullopt;  // counted when run
  (o.ok() ? accepted_ : rejected_).fetch_add(1, std::memory_order_relaxed);
  return o;
}

Outcome RequestHandler::run_deferred(const DeferredCommand& d) {
  return judge([&] {
    if (d.move) return move(d.args, d.axes, d.client, d.request_id, nullptr);
    if (d.kind == nanoloop_msg_START_EXCITATION)
      return start_excitation(d.axis, d.args, d.request_id);
    if (d.kind == nanoloop_msg_START_LEARNING) return start_learning(d.axis, d.args, d.request_id);
    return d.kind == nanoloop_msg_TUNE ? tune(d.axis, d.args, d.request_id, d.force)
                                       : select_controller(d.axis, d.args, d.request_id, d.force);
  });
}

Outcome RequestHandler::refuse(ReplyCode code, std::string message) {
  rejected_.fetch_add(1, std::memory_order_relaxed);
  return {code, std::move(message)};
}

// ---- the control lease -------------------------------------------------------------------

namespace {
std::string wall_text(std::chrono::system_clock::time_point t) {
  const std::time_t tt = std::chrono::system_clock::to_time_t(t);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  return fmt::format("{:04}-{:02}-{:02} {:02}:{:02}:{:02} UTC", tm.tm_year + 1900, tm.tm_mon + 1,
                     tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec);
}
std::string holder_text(const LeaseHolder& h) {
  return fmt::format("{} on host {} since {}", sanitize(h.client, kMaxName),
                     sanitize(h.host, kMaxName), wall_text(h.since));
}
}  // namespace

void RequestHandler::lease_log(const std::string& line) const {
  if (lease_log_) lease_log_(line);
}

void RequestHandler::expire_lease() {
  std::optional<LeaseHolder> gone;
  {
    const std::lock_guard lock(lease_mu_);
    if (lease_ && now_() >= lease_->expires) gone = std::exchange(lease_, std::nullopt);
  }
  if (gone)
    lease_log(
        fmt::format("control lease of {} expired: not renewed for {} ms (its client died or "
                    "lost the network); nothing in the loop changed",
                    holder_text(*gone), kLeaseDuration.count()));
}

std::optional<LeaseHolder> RequestHandler::lease() const {
  const std::lock_guard lock(lease_mu_);
  return lease_;
}

void RequestHandler::require_lease(const std::string& client, const std::string& what,
                                   bool even_if_free) {
  expire_lease();
  const std::lock_guard lock(lease_mu_);
  if (lease_ && !client.empty() && lease_->client == client) return;
  if (lease_)
    reject(ReplyCode::kLeased,
           fmt::format("{}: refused, controlled by {} (`--steal REASON` takes the lease over)",
                       what, holder_text(*lease_)));
  if (even_if_free)
    reject(ReplyCode::kLeased,
           fmt::format("{}: needs the control lease, and this client ({}) does not hold it: "
                       "acquire it first (the nanoloop client does)",
                       what,
                       client.empty() ? std::string("no client id") : sanitize(client, kMaxName)));
}

Outcome RequestHandler::lease_command(const nanoloop_msg_Command& m) {
  const std::string name = to_string(m.kind);
  const std::string client = str_of(m.client);
  const std::string args = str_of(m.args);
  if (client.empty())
    reject(ReplyCode::kMalformed, fmt::format("{}: the command has no client id", name));
  expire_lease();
  const SteadyClock::time_point now = now_();
  if (m.kind != nanoloop_msg_ACQUIRE_LEASE) {
    if (!blank(args))
      reject(ReplyCode::kMalformed,
             fmt::format("{}: takes no args, got '{}'", name, sanitize(args)));
    std::optional<LeaseHolder> released;
    {
      const std::lock_guard lock(lease_mu_);
      const bool mine = lease_ && lease_->client == client;
      if (!mine && m.kind == nanoloop_msg_RELEASE_LEASE && !lease_)
        return {ReplyCode::kOk, "ok: the control lease was not held"};
      if (!mine)
        reject(ReplyCode::kLeased,
               lease_ ? fmt::format("{}: refused, controlled by {}", name, holder_text(*lease_))
                      : fmt::format("{}: this client does not hold the control lease (it expired "
                                    "or was never acquired): acquire it again",
                                    name));
      if (m.kind == nanoloop_msg_RENEW_LEASE) {
        lease_->expires = now + kLeaseDuration;
        return {ReplyCode::kOk, fmt::format("ok: lease renewed for {} ms", kLeaseDuration.count())};
      }
      released = std::exchange(lease_, std::nullopt);
    }
    lease_log(fmt::format("control lease of {} released", holder_text(*released)));
    return {ReplyCode::kOk, "ok: control lease released"};
  }
  // acquire-lease "host=H [reason=TEXT]": the reason is the rest of args, spaces and all.
  std::string host, reason;
  std::string_view rest(args);
  const std::size_t r = rest.find("reason=");
  if (r != std::string_view::npos) {
    reason = std::string(rest.substr(r + 7));
    rest = rest.substr(0, r);
  }
  for (const KeyValue& kv : parse_key_values(rest, name)) {
    if (kv.key != "host")
      reject(ReplyCode::kMalformed,
             fmt::format("{}: unknown key '{}' (allowed: host, reason)", name, sanitize(kv.key)));
    host = kv.value;
  }
  if (host.empty() || host.size() > kMaxName)
    reject(ReplyCode::kMalformed,
           fmt::format("{}: host '{}' is not allowed (1 to {} bytes: host=NAME)", name,
                       sanitize(host, kMaxName), kMaxName));
  std::optional<LeaseHolder> stolen;
  LeaseHolder now_held;
  {
    const std::lock_guard lock(lease_mu_);
    if (lease_ && lease_->client == client) {
      lease_->expires = now + kLeaseDuration;
      return {ReplyCode::kOk,
              fmt::format("ok: control lease held (renewed for {} ms)", kLeaseDuration.count())};
    }
    if (lease_ && !m.force)
      reject(ReplyCode::kLeased,
             fmt::format("{}: refused, controlled by {} (`--steal REASON` takes it over)", name,
                         holder_text(*lease_)));
    if (lease_ && blank(reason))
      reject(ReplyCode::kMalformed,
             fmt::format("{}: taking the lease over from {} needs a reason (--steal REASON)", name,
                         holder_text(*lease_)));
    stolen = lease_;
    lease_ = LeaseHolder{client, host, std::chrono::system_clock::now(), now + kLeaseDuration};
    now_held = *lease_;
  }
  if (stolen) {
    lease_log(fmt::format("control lease taken over by {} from {}: reason: {}",
                          holder_text(now_held), holder_text(*stolen), sanitize(reason)));
    return {ReplyCode::kOk, fmt::format("ok: control lease taken over from {} (reason: {})",
                                        holder_text(*stolen), sanitize(reason))};
  }
  lease_log(fmt::format("control lease acquired by {}", holder_text(now_held)));
  return {ReplyCode::kOk, fmt::format("ok: control lease acquired for {} ms (renew it every {} ms)",
                                      kLeaseDuration.count(), kLeaseRenew.count())};
}

std::size_t RequestHandler::axis_index(const std::string& name, const char* what) const {
  if (const AxisConfig* a = config_.find_axis(name))
    return static_cast<std::size_t>(a - config_.axes.data());
  throw Rejection(ReplyCode::kUnknownAxis,
                  fmt::format("{}: axis '{}' is not one of {}", what, sanitize(name, kMaxName),
                              axis_names(config_)));
}

std::vector<std::size_t> RequestHandler::axes_of(const std::string& name, const char* what) const {
  std::vector<std::size_t> out;
  if (name == kAllAxes) {
    for (std::size_t i = 0; i < config_.axes.size(); ++i) out.push_back(i);
    return out;
  }
  try {
    out.push_back(axis_index(name, what));
  } catch (const Rejection& r) {
    throw Rejection(r.code(), std::string(r.what()) + " (or all)");
  }
  return out;
}

void RequestHandler::push_all(const std::vector<Command>& cs) {
  for (std::size_t k = 0; k < cs.size(); ++k) {
    if (!producer_->push(cs[k], push_timeout_)) {
      throw Rejection(
          ReplyCode::kBusy,
          k == 0 ? fmt::format("command ring full for {} ms: try again", push_timeout_.count())
                 : fmt::format("command ring full for {} ms after {} of {} axes: try again",
                               push_timeout_.count(), k, cs.size()));
    }
  }
}

Outcome RequestHandler::setpoint(const nanoloop_msg_Setpoint& s) {
  const std::string axis = str_of(s.axis);
  const std::size_t i = axis_index(axis, "setpoint");
  require_lease(str_of(s.client), fmt::format("setpoint {}", axis), false);
  const std::string what = fmt::format("setpoint {} value", axis);
  check_finite(s.value, what);
  if (s.has_velocity) check_finite(s.velocity, fmt::format("setpoint {} velocity", axis));
  const AxisLimits& l = limits_[i];
  if (s.value < l.ref_min || s.value > l.ref_max)
    reject(ReplyCode::kOutOfRange,
           fmt::format("{}: {} is outside the reference limits {}", what, s.value, limits_text(l)));
  if (s.has_velocity && !(s.velocity > 0.0))
    reject(ReplyCode::kOutOfRange,
           fmt::format("setpoint {} velocity: {} is not allowed (> 0: the speed of the move; "
                       "without a velocity it moves at the slew limit)",
                       axis, s.velocity));
  if (s.has_velocity && s.velocity > l.slew_per_s)
    reject(ReplyCode::kOutOfRange,
           fmt::format("setpoint {} velocity: {} is above the axis's slew limit {}", axis,
                       s.velocity, l.slew_per_s));
  const CycleRecord r = latest_();
  if (r.axes[i].state != AxisState::kRunning)
    reject(ReplyCode::kWrongState, not_running("setpoint", axis, r, i));
  Command cmd;
  cmd.kind = Command::Kind::kSetpoint;
  cmd.axis = static_cast<std::uint8_t>(i);
  cmd.value = s.value;
  cmd.velocity = s.has_velocity ? s.velocity : 0.0;
  push_all({cmd});
  if (s.has_velocity)
    return {ReplyCode::kOk, fmt::format("ok: {} -> {} at {}/s", axis, s.value, s.velocity)};
  return {ReplyCode::kOk, fmt::format("ok: {} -> {}", axis, s.value)};
}

Outcome RequestHandler::trajectory(const nanoloop_msg_Trajectory& t,
                                   std::optional<DeferredCommand>* deferred) {
  return move(str_of(t.spec), str_of(t.axes), str_of(t.client), t.request_id, deferred);
}

Outcome RequestHandler::move(const std::string& spec_raw, const std::string& axes_raw,
                             const std::string& client, std::uint64_t request_id,
                             std::optional<DeferredCommand>* deferred) {
  const std::string spec = sanitize(spec_raw);  // what the messages repeat
  const std::string axes_text = sanitize(axes_raw);
  std::vector<std::string> names;
  try {
    names = split_axes(axes_raw);
  } catch (const Rejection& r) {
    reject(r.code(), fmt::format("trajectory: {}", r.what()));
  }
  std::vector<std::size_t> axes;
  for (const std::string& n : names) axes.push_back(axis_index(n, "trajectory"));
  require_lease(client, fmt::format("trajectory {}", axes_text), false);
  Trajectory traj;
  try {
    traj = parse_trajectory(spec_raw);
  } catch (const std::exception& e) {
    reject(ReplyCode::kMalformed, fmt::format("trajectory: {}", sanitize(e.what(), kMaxMessage)));
  }
  if (traj.axis_count() != axes.size()) {
    reject(ReplyCode::kMalformed,
           traj.axis_count() == 2
               ? fmt::format("trajectory '{}': a circle moves two axes (axes \"x,y\"), got '{}'",
                             spec, axes_text)
               : fmt::format("trajectory '{}': a {} moves one axis, got '{}'", spec,
                             to_string(traj.kind()), axes_text));
  }
  const CycleRecord r = latest_();
  for (std::size_t k = 0; k < axes.size(); ++k)
    if (r.axes[axes[k]].state != AxisState::kRunning)
      reject(ReplyCode::kWrongState, not_running("trajectory", names[k], r, axes[k]));
  for (std::size_t k = 0; k < axes.size(); ++k) {
    AxisLimits l;
    {
      const std::lock_guard lock(specs_mu_);  // a move may run on the worker (inversion)
      l = limits_[axes[k]];
    }
    const auto [lo, hi] = excursion(traj, k, r.axes[axes[k]].sample.reference);
    if (lo < l.ref_min || hi > l.ref_max)
      reject(ReplyCode::kOutOfRange, fmt::format("trajectory {} '{}': the reference would span "
                                                 "[{}, {}], outside the reference limits {}",
                                                 names[k], spec, lo, hi, limits_text(l)));
  }
  Command cmd;
  cmd.kind = Command::Kind::kTrajectory;
  cmd.axis = static_cast<std::uint8_t>(axes[0]);
  if (axes.size() > 1) cmd.axis2 = static_cast<std::uint8_t>(axes[1]);
  cmd.id = request_id;
  cmd.trajectory = traj;
  if (inversion_applies(axes[0], traj)) {  // model-inversion feedforward: the table first
    if (deferred != nullptr) {
      *deferred = DeferredCommand{client, request_id, nanoloop_msg_TUNE, axes[0], spec_raw,
                                  false,  true,       axes_raw};
      return {};
    }
    const std::string ff =
        push_move_with_inversion(axes[0], cmd, fmt::format("trajectory {} '{}'", axes_text, spec));
    return {ReplyCode::kOk, fmt::format("ok: {} {}; {}", axes_text, spec, ff)};
  }
  push_all({cmd});
  return {ReplyCode::kOk, fmt::format("ok: {} {}", axes_text, spec)};
}

Outcome RequestHandler::command(const nanoloop_msg_Command& m,
                                std::optional<DeferredCommand>* deferred) {
  const int kind = static_cast<int>(m.kind);
  if (kind < static_cast<int>(nanoloop_msg_ARM) || kind > static_cast<int>(kLastCommandKind))
    reject(ReplyCode::kMalformed,
           fmt::format("command: kind {} is not one of arm, disarm, reset-fault, tune, set-limits, "
                       "stop-trajectory, select-controller, start-excitation, stop-excitation, "
                       "acquire-lease, renew-lease, release-lease, start-learning, stop-learning",
                       kind));
  if (m.kind == nanoloop_msg_ACQUIRE_LEASE || m.kind == nanoloop_msg_RENEW_LEASE ||
      m.kind == nanoloop_msg_RELEASE_LEASE)
    return lease_command(m);
  const std::string name = to_string(m.kind);
  const std::string axis = str_of(m.axis);
  const std::string args = str_of(m.args);
  const std::string client = str_of(m.client);
  if (!accepts_all_axes(m.kind)) {  // tune, set-limits, select-controller, *-excitation: one axis
    if (axis == kAllAxes)
      reject(ReplyCode::kUnknownAxis, fmt::format("{}: axis 'all' is not allowed (one axis: {})",
                                                  name, axis_names(config_)));
    const std::size_t i = axis_index(axis, name.c_str());
    require_lease(client, fmt::format("{} {}", name, axis), false);
    if (heavy(m.kind) && deferred != nullptr) {
      *deferred = DeferredCommand{client, m.request_id, m.kind, i, args, m.force, false, {}};
      return {};
    }
    if (m.kind == nanoloop_msg_TUNE) return tune(i, args, m.request_id, m.force);
    if (m.kind == nanoloop_msg_SELECT_CONTROLLER)
      return select_controller(i, args, m.request_id, m.force);
    if (m.kind == nanoloop_msg_START_EXCITATION) return start_excitation(i, args, m.request_id);
    if (m.kind == nanoloop_msg_STOP_EXCITATION) return stop_excitation(i, args, m.request_id);
    if (m.kind == nanoloop_msg_START_LEARNING) return start_learning(i, args, m.request_id);
    if (m.kind == nanoloop_msg_STOP_LEARNING) return stop_learning(i, args);
    return set_limits(i, args, m.request_id);
  }
  const std::vector<std::size_t> axes = axes_of(axis, name.c_str());
  // Anyone may make the hardware safe; a FAULT is reset only by the lease's holder.
  if (m.kind != nanoloop_msg_DISARM)
    require_lease(client, fmt::format("{} {}", name, sanitize(axis, kMaxName)),
                  m.kind == nanoloop_msg_RESET_FAULT);
  if (!blank(args))
    reject(ReplyCode::kMalformed, fmt::format("{}: takes no args, got '{}'", name, sanitize(args)));
  const CycleRecord r = latest_();
  std::vector<Command> cs;
  std::string done;
  const auto note = [&](std::size_t i, const std::string& what) {
    done += fmt::format("{}{} {}", done.empty() ? "" : ", ", config_.axes[i].name, what);
  };
  for (std::size_t i : axes) {
    const AxisState st = r.axes[i].state;
    Command cmd;
    cmd.axis = static_cast<std::uint8_t>(i);
    cmd.id = m.request_id;
    switch (m.kind) {
      case nanoloop_msg_ARM:
        if (st == AxisState::kFault)
          reject(ReplyCode::kWrongState, fmt::format("arm {}: the axis is {}: reset it first",
                                                     config_.axes[i].name, state_text(r, i)));
        if (st == AxisState::kDisabled) {
          cmd.kind = Command::Kind::kArm;
          cs.push_back(cmd);
          note(i, "arming");
        } else {
          note(i, fmt::format("already {}", to_string(st)));
        }
        break;
      case nanoloop_msg_DISARM:
        if (st == AxisState::kArmed || st == AxisState::kRunning) {
          cmd.kind = Command::Kind::kDisarm;
          cs.push_back(cmd);
          note(i, "disarmed");
        } else {
          note(i, fmt::format("already {}", state_text(r, i)));
        }
        break;
      case nanoloop_msg_RESET_FAULT:
        if (st == AxisState::kFault) {
          cmd.kind = Command::Kind::kResetFault;
          cs.push_back(cmd);
          note(i, fmt::format("reset from {}", to_string(r.axes[i].cause)));
        } else {
          note(i, fmt::format("not in FAULT ({})", to_string(st)));
        }
        break;
      case nanoloop_msg_STOP_TRAJECTORY:
        cmd.kind = Command::Kind::kStopTrajectory;
        cs.push_back(cmd);
        note(i, "stopped");
        break;
      default:
        break;
    }
  }
  push_all(cs);
  return {ReplyCode::kOk, fmt::format("ok: {}", done)};
}

std::string RequestHandler::swap_in(std::size_t i, const ControllerSpec& spec,
                                    const std::string& what, std::uint64_t id, bool force) {
  const AxisConfig& a = config_.axes[i];
  Command cmd;
  GateVerdict v;
  DesignedController d;
  std::vector<controllers::FilterSection> filters;
  try {
    d = design_controller(spec);
    filters = resolve_filters(a.filters, d, config_.period_s());
    cmd.coefficients = discretize_controller(spec, d, config_.period_s(), a.output, filters);
    // A config that never met a backend (tests, tools) is judged on the design plant.
    const GatePlant plant = a.gate_plant.source.empty()
                                ? design_gate_plant(a, "no backend model was recorded")
                                : a.gate_plant;
    v = judge_controller(plant, cmd.coefficients, config_.gate, force || spec.allow_low_margin);
  } catch (const std::exception& e) {
    reject(ReplyCode::kBadTune, fmt::format("{}: {} design: {}", what, spec.method(), e.what()));
  }
  if (!v.accepted)
    reject(
        v.stable ? ReplyCode::kLowMargin : ReplyCode::kUnstable,
        fmt::format("{}: {} refused by the stability gate, the running controller is unchanged: {}",
                    what, spec.method(), v.text));
  cmd.kind = Command::Kind::kSwapController;
  cmd.axis = static_cast<std::uint8_t>(i);
  cmd.id = id;
  push_all({cmd});
  // What the loop runs now, for the learning law (start-learning designs L from it).
  config_.axes[i].coefficients = cmd.coefficients;
  config_.axes[i].design = d;
  const std::lock_guard lock(specs_mu_);
  specs_[i] = spec;
  running_[i] = {std::move(d), cmd.coefficients, std::move(filters)};
  return v.text;
}

ControllerInfo RequestHandler::info(std::size_t i) const {
  const AxisConfig& a = config_.axes.at(i);
  const std::lock_guard lock(specs_mu_);
  const Running& r = running_.at(i);
  return make_controller_info(specs_[i], r.designed, r.coefficients, r.filters, config_.rate_hz,
                              limits_[i], a.following_error_max, a.saturation_max_s);
}

std::string RequestHandler::method(std::size_t i) const {
  const std::lock_guard lock(specs_mu_);
  return specs_.at(i).method();
}

Outcome RequestHandler::tune(std::size_t i, const std::string& args, std::uint64_t id, bool force) {
  const AxisConfig& a = config_.axes[i];
  const std::string what = fmt::format("tune {}", a.name);
  ControllerSpec spec = specs_[i];
  const std::vector<KeyValue> kvs = parse_key_values(args, what);
  if (kvs.empty()) {
    reject(ReplyCode::kMalformed,
           fmt::format("{}: no parameters given ({} takes {})", what, spec.method(),
                       fmt::join(tune_keys(spec.method()), ", ")));
  }
  for (const KeyValue& kv : kvs) apply_tune(spec, what, kv);
  const std::string verdict = swap_in(i, spec, what, id, force);
  return {ReplyCode::kOk, fmt::format("ok: {} {} {}: new coefficients swapped in; {}", a.name,
                                      spec.method(), sanitize(args), verdict)};
}

Outcome RequestHandler::select_controller(std::size_t i, const std::string& yaml, std::uint64_t id,
                                          bool force) {
  const AxisConfig& a = config_.axes[i];
  const std::string what = fmt::format("select-controller {}", a.name);
  if (blank(yaml))
    reject(ReplyCode::kMalformed,
           fmt::format("{}: no controller given (the YAML of a config's axes[].controller)", what));
  ControllerSpec spec;
  try {
    spec = read_controller_text(yaml, what);
  } catch (const ConfigError& e) {
    reject(ReplyCode::kBadTune, sanitize(e.what(), kMaxMessage));
  }
  const std::string before = specs_[i].method();
  const std::string verdict = swap_in(i, spec, what, id, force);
  return {ReplyCode::kOk, fmt::format("ok: {} {} -> {}: new controller swapped in; {}", a.name,
                                      before, spec.method(), verdict)};
}

Outcome RequestHandler::set_limits(std::size_t i, const std::string& args, std::uint64_t id) {
  const AxisConfig& a = config_.axes[i];
  const std::string what = fmt::format("set-limits {}", a.name);
  const LimitsArgs l = parse_limits_args(args, what);
  AxisLimits next = limits_[i];
  if (l.ref_min && l.ref_max) {
    if (*l.ref_min < a.limits.ref_min || *l.ref_max > a.limits.ref_max)
      reject(ReplyCode::kOutOfRange,
             fmt::format("{}: reference [{}, {}] is outside the configured range {}", what,
                         *l.ref_min, *l.ref_max, limits_text(a.limits)));
    next.ref_min = *l.ref_min;
    next.ref_max = *l.ref_max;
  }
  if (l.slew_per_s) {
    if (*l.slew_per_s > a.limits.slew_per_s)
      reject(ReplyCode::kOutOfRange, fmt::format("{}: slew {} is above the configured {}", what,
                                                 *l.slew_per_s, a.limits.slew_per_s));
    next.slew_per_s = *l.slew_per_s;
  }
  Command cmd;
  cmd.kind = Command::Kind::kSetLimits;
  cmd.axis = static_cast<std::uint8_t>(i);
  cmd.id = id;
  cmd.limits = next;
  push_all({cmd});
  {
    const std::lock_guard lock(
        specs_mu_);  // info() reads it from other threads, moves on the worker
    limits_[i] = next;
  }
  return {ReplyCode::kOk,
          fmt::format("ok: {} reference {} slew {}", a.name, limits_text(next), next.slew_per_s)};
}

// ---- identification excitation ----------------------------------------------------------

const ExcitationPlan* RequestHandler::excitation_plan(std::size_t axis) const {
  const std::lock_guard lock(excitation_mu_);
  return excitations_.at(axis).plan.get();
}

Outcome RequestHandler::start_excitation(std::size_t i, const std::string& args, std::uint64_t id) {
  const AxisConfig& a = config_.axes[i];
  const std::string what = fmt::format("start-excitation {}", a.name);
  // "SPEC [point=P]": the spec is the first word (its grammar has no spaces), then key=value.
  const std::size_t b = args.find_first_not_of(" \t");
  if (b == std::string::npos)
    reject(ReplyCode::kMalformed,
           fmt::format("{}: no excitation given (args: SPEC "
                       "[point=plant-input|reference|open-loop], SPEC one of: "
                       "{})",
                       what, excitation_grammar()));
  const std::size_t e = std::min(args.find_first_of(" \t", b), args.size());
  const std::string spec = args.substr(b, e - b);
  ExcitationPoint point = ExcitationPoint::kPlantInput;
  for (const KeyValue& kv : parse_key_values(std::string_view(args).substr(e), what)) {
    if (kv.key != "point")
      reject(ReplyCode::kMalformed,
             fmt::format("{}: unknown key '{}' after the spec (allowed: point)", what,
                         sanitize(kv.key)));
    try {
      point = parse_excitation_point(kv.value);
    } catch (const std::invalid_argument& ex) {
      reject(ReplyCode::kMalformed, fmt::format("{}: {}", what, sanitize(ex.what(), kMaxMessage)));
    }
  }
  const CycleRecord r = latest_();
  if (r.axes[i].state != AxisState::kRunning)
    reject(ReplyCode::kWrongState, not_running("start-excitation", a.name, r, i));
  const std::lock_guard lock(excitation_mu_);
  ExcitationRun& run = excitations_[i];
  // The loop may still point into the previous plan: until it has taken every start pushed and
  // has no run engaged, that plan stays and no new one is started.
  if (r.axes[i].excitation_engaged || r.axes[i].excitation_starts < run.pushed)
    reject(ReplyCode::kWrongState,
           fmt::format("{}: an excitation run is already engaged on the axis ({}): stop-excitation "
                       "{} first, or "
                       "wait for it to end",
                       what, run.plan ? sanitize(run.plan->spec) : std::string("started before"),
                       a.name));
  std::unique_ptr<ExcitationPlan> plan;
  try {
    plan = std::make_unique<ExcitationPlan>(parse_excitation(spec, config_.rate_hz));
  } catch (const std::exception& ex) {
    reject(ReplyCode::kMalformed, fmt::format("{}: {}", what, sanitize(ex.what(), kMaxMessage)));
  }
  const controllers::OutputLimits& out = a.output;
  const bool bounded = std::isfinite(out.min) && std::isfinite(out.max);
  if (point == ExcitationPoint::kOpenLoop && !bounded)
    reject(ReplyCode::kOutOfRange,
           fmt::format("{}: point=open-loop needs finite output limits (limits.output), and the "
                       "axis has [{}, {}] "
                       "(allowed without them: point=plant-input or point=reference)",
                       what, out.min, out.max));
  // d is symmetric about 0 (every kind): from where the axis is now, +-peak must stay inside
  // the range it is added in, or the run is clamped (and trips on saturation) from its start.
  const double peak = plan->amplitude_peak;
  if (point == ExcitationPoint::kReference) {
    const AxisLimits& l = limits_[i];
    const double ref = r.axes[i].sample.reference;
    if (ref - peak < l.ref_min || ref + peak > l.ref_max)
      reject(
          ReplyCode::kOutOfRange,
          fmt::format(
              "{}: amplitude: the peak {} of d around the reference {} spans [{}, {}], outside the "
              "reference limits {} (allowed: a peak of at most {})",
              what, peak, ref, ref - peak, ref + peak, limits_text(l),
              std::max(0.0, std::min(ref - l.ref_min, l.ref_max - ref))));
  } else if (bounded) {
    const double u = r.axes[i].sample.output;
    if (u - peak < out.min || u + peak > out.max)
      reject(ReplyCode::kOutOfRange,
             fmt::format("{}: amplitude: the peak {} of d around the output {} spans [{}, {}], "
                         "outside the output "
                         "limits [{}, {}] (allowed: a peak of at most {})",
                         what, peak, u, u - peak, u + peak, out.min, out.max,
                         std::max(0.0, std::min(u - out.min, out.max - u))));
  }
  const auto fade =
      static_cast<std::uint32_t>(std::max(1L, std::lround(kExcitationFadeS * config_.rate_hz)));
  Command cmd;
  cmd.kind = Command::Kind::kStartExcitation;
  cmd.axis = static_cast<std::uint8_t>(i);
  cmd.id = id;
  cmd.excitation = plan->excitation(point, fade);
  // The old plan goes only now: the loop took its start and has ended its run (checked above).
  run.plan = std::move(plan);
  try {
    push_all({cmd});
  } catch (const Rejection&) {
    run.plan.reset();  // not pushed: the loop never saw it
    throw;
  }
  ++run.pushed;
  const ExcitationPlan& p = *run.plan;
  return {
      ReplyCode::kOk,
      fmt::format("ok: {} excitation at the {}: {}; {} samples, {:.6g} s", a.name, to_string(point),
                  sanitize(p.describe(), kMaxMessage / 2), p.cycles(), p.duration_s())};
}

Outcome RequestHandler::stop_excitation(std::size_t i, const std::string& args, std::uint64_t id) {
  const AxisConfig& a = config_.axes[i];
  if (!blank(args))
    reject(ReplyCode::kMalformed,
           fmt::format("stop-excitation {}: takes no args, got '{}'", a.name, sanitize(args)));
  const CycleRecord r = latest_();
  Command cmd;
  cmd.kind = Command::Kind::kStopExcitation;
  cmd.axis = static_cast<std::uint8_t>(i);
  cmd.id = id;
  push_all({cmd});
  return {ReplyCode::kOk, r.axes[i].excitation_engaged
                              ? fmt::format("ok: {} excitation fading out", a.name)
                              : fmt::format("ok: {} had no excitation playing", a.name)};
}

// ---- learning feedforward ----------------------------------------------------------------

Outcome RequestHandler::start_learning(std::size_t i, const std::string& args, std::uint64_t id) {
  const AxisConfig& a = config_.axes[i];
  const std::string what = fmt::format("start-learning {}", a.name);
  const LearningArgs la = parse_learning_args(args, what);
  const CycleRecord r = latest_();
  if (r.axes[i].state != AxisState::kRunning)
    reject(ReplyCode::kWrongState, not_running("start-learning", a.name, r, i));
  Trajectory traj;
  try {
    traj = parse_trajectory(la.spec);
  } catch (const std::exception& e) {
    reject(ReplyCode::kMalformed, fmt::format("{}: {}", what, sanitize(e.what(), kMaxMessage)));
  }
  if (!traj.periodic())
    reject(ReplyCode::kMalformed,
           fmt::format("{}: '{}': learning needs a periodic trajectory (triangle, sine, or circle "
                       "with=AXIS)",
                       what, sanitize(la.spec)));
  // A circle: this axis runs its x, with= names the one that runs its y.
  std::vector<std::size_t> axes{i};
  if (traj.axis_count() == 2) {
    if (la.with.empty())
      reject(ReplyCode::kMalformed,
             fmt::format("{}: '{}' drives two axes: say with=AXIS, the axis that runs its y (one "
                         "of {})",
                         what, sanitize(la.spec), axis_names(config_)));
    const std::size_t j = axis_index(la.with, "start-learning with");
    if (j == i)
      reject(ReplyCode::kMalformed,
             fmt::format("{}: with={}: the circle's y needs another axis than its x", what,
                         config_.axes[j].name));
    if (r.axes[j].state != AxisState::kRunning)
      reject(ReplyCode::kWrongState, not_running("start-learning", config_.axes[j].name, r, j));
    axes.push_back(j);
  } else if (!la.with.empty()) {
    reject(ReplyCode::kMalformed,
           fmt::format("{}: with={} is for a circle's second axis; '{}' drives one axis", what,
                       la.with, sanitize(la.spec)));
  }
  for (std::size_t k = 0; k < axes.size(); ++k) {
    const AxisLimits& l = limits_[axes[k]];
    const auto [lo, hi] = excursion(traj, k, r.axes[axes[k]].sample.reference);
    if (lo < l.ref_min || hi > l.ref_max)
      reject(
          ReplyCode::kOutOfRange,
          fmt::format("{} '{}': the reference of axis {} would span [{}, {}], outside the "
                      "reference limits {}",
                      what, sanitize(la.spec), config_.axes[axes[k]].name, lo, hi, limits_text(l)));
  }
  if (axes.size() == 1) return {ReplyCode::kOk, learner_->start(i, a, la, id)};
  return {ReplyCode::kOk, learner_->start_circle(i, a, axes[1], config_.axes[axes[1]], la, id)};
}

Outcome RequestHandler::stop_learning(std::size_t i, const std::string& args) {
  const AxisConfig& a = config_.axes[i];
  const std::size_t b = args.find_first_not_of(" \t");
  const std::string word =
      b == std::string::npos ? std::string() : args.substr(b, args.find_last_not_of(" \t") + 1 - b);
  if (!word.empty() && word != "fade-out")
    reject(ReplyCode::kMalformed,
           fmt::format("stop-learning {}: '{}' is not allowed (no args, or fade-out)", a.name,
                       sanitize(args)));
  return {ReplyCode::kOk, learner_->stop(i, word == "fade-out")};
}

}  // namespace nanoloop::daemon::dds
