// nanoloopd's learner (learner.hpp): the law of `nanoloop simulate --learn` on the running loop.
#include "nanoloop/daemon/dds/learner.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <pthread.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <utility>

namespace nanoloop::daemon::dds {

namespace id = controllers::ident;

namespace {

std::string key_of(const std::string& axis, double rate_hz, const Trajectory& t) {
  std::string k = fmt::format("{}_{:.0f}Hz_{}_a{:.6g}_f{:.10g}", axis, rate_hz, to_string(t.kind()),
                              t.amplitude(), t.freq_hz());
  for (char& c : k)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_' ||
          c == '+'))
      c = '_';
  return k;
}

std::vector<double> scaled(std::vector<double> u, double k) {
  for (double& v : u) v *= k;
  return u;
}

}  // namespace

Learner::Learner(const Config& config, CommandProducer& producer, std::string dir,
                 std::chrono::milliseconds push_timeout)
    : config_(config),
      producer_(&producer),
      dir_(std::move(dir)),
      push_timeout_(push_timeout),
      axes_(config.axes.size()) {
  thread_ = std::thread([this] {
    pthread_setname_np(pthread_self(), "nanoloop-learn");
    main();
  });
}

Learner::~Learner() {
  {
    const std::lock_guard lock(mu_);
    quit_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void Learner::log(const std::string& line) const {
  if (log_) log_(line);
}

void Learner::set_dir(std::string dir) {
  const std::lock_guard lock(mu_);
  dir_ = std::move(dir);
}

std::string Learner::file_of(const std::string& key) const {
  return (std::filesystem::path(dir_) / (key + ".json")).string();
}

FeedforwardTable Learner::adopt(std::size_t i, const std::vector<double>& u, bool one_shot) {
  Axis& a = axes_[i];
  Table t;
  t.id = next_id_++;
  t.u = u;
  t.set_number = ++a.sets_pushed;  // the loop counts a table riding with a trajectory too
  a.owned.push_back(std::move(t));
  active_.store(true, std::memory_order_release);  // owned: on_record follows the loop's side
  const Table& o = a.owned.back();
  return {o.u.data(), static_cast<std::uint32_t>(o.u.size()), o.id, one_shot};
}

void Learner::unadopt(std::size_t i) {
  Axis& a = axes_[i];
  a.owned.pop_back();  // never pushed: the loop never saw it
  --a.sets_pushed;
}

std::uint64_t Learner::hand_over(std::size_t i, const std::vector<double>& u) {
  Command c;
  c.kind = Command::Kind::kSetFeedforward;
  c.axis = static_cast<std::uint8_t>(i);
  c.feedforward = adopt(i, u);
  if (!producer_->push(c, push_timeout_)) {
    unadopt(i);
    throw Rejection(ReplyCode::kBusy,
                    fmt::format("command ring full for {} ms: try again", push_timeout_.count()));
  }
  return c.feedforward.id;
}

void Learner::push_with_tables(Command& trajectory, const std::vector<std::size_t>& axes,
                               const std::vector<const std::vector<double>*>& tables,
                               bool one_shot) {
  std::vector<std::size_t> adopted;
  for (std::size_t k = 0; k < axes.size() && k < tables.size() && k < 2; ++k) {
    if (tables[k] == nullptr || tables[k]->empty()) continue;
    (k == 0 ? trajectory.feedforward : trajectory.feedforward2) =
        adopt(axes[k], *tables[k], one_shot);
    adopted.push_back(axes[k]);
  }
  if (!producer_->push(trajectory, push_timeout_)) {
    for (auto it = adopted.rbegin(); it != adopted.rend(); ++it) unadopt(*it);
    throw Rejection(ReplyCode::kBusy,
                    fmt::format("command ring full for {} ms: try again", push_timeout_.count()));
  }
}

void Learner::push_trajectory_with_tables(const Command& trajectory,
                                          const std::vector<std::size_t>& axes,
                                          const std::vector<const std::vector<double>*>& tables,
                                          bool one_shot) {
  const std::lock_guard lock(mu_);
  Command c = trajectory;
  push_with_tables(c, axes, tables, one_shot);
}

void Learner::watch(Axis& a, std::uint64_t table, bool first) {
  a.watch = table;
  a.watch_set = a.sets_pushed;
  a.seen = false;
  a.first_trial = first;
  a.got = 0;
  a.event = Axis::Event::kNone;
  active_.store(true, std::memory_order_release);
}

Learner::Prepared Learner::prepare(std::size_t i, const AxisConfig& ac, const LearningArgs& args,
                                   const std::optional<LearningModel>& given,
                                   const PeriodicPlan& plan, std::size_t component,
                                   const std::string& what) {
  const auto n = static_cast<std::size_t>(plan.period_samples);
  Prepared p;
  p.axis = i;
  p.component = component;
  // A circle's y table is not its x table: the component is part of the key and the file.
  p.key = key_of(ac.name, config_.rate_hz, plan.trajectory) +
          (component == 0 ? std::string() : fmt::format("_c{}", component));
  const Axis& a = axes_[i];
  if (a.run && a.run->running())
    throw Rejection(ReplyCode::kWrongState,
                    fmt::format("{}: learning already runs on the axis {} ({}): stop-learning {} "
                                "first",
                                what, ac.name, sanitize(a.status.spec), ac.name));
  // A table kept from an earlier run of this trajectory: in memory, else in the directory.
  if (const auto it = kept_.find(p.key); it != kept_.end()) {
    p.start = it->second;
    p.start_source = "kept in memory";
  } else if (!dir_.empty() && std::filesystem::exists(file_of(p.key))) {
    try {
      FeedforwardFile f = read_feedforward_file(file_of(p.key));
      check_feedforward_file(f, file_of(p.key), ac.name, config_.rate_hz, plan.trajectory, n,
                             component);
      p.start = std::move(f.table);
      p.start_source = file_of(p.key);
      kept_[p.key] = p.start;
    } catch (const std::exception& e) {
      log(fmt::format("{}: the kept table of axis {} is not used: {}", what, ac.name, e.what()));
    }
  }
  if (args.iterations == 0 && p.start.empty())
    throw Rejection(ReplyCode::kWrongState,
                    fmt::format("{}: iterations=0 plays a kept table, and none is kept for {} "
                                "on axis {} at {} Hz: learn it first (iterations >= 1)",
                                what, sanitize(args.spec), ac.name, config_.rate_hz));
  if (args.iterations > 0) {
    try {
      p.params = learning_params(config_, ac, args.cutoff_hz, args.gain, "cutoff-hz=F");
    } catch (const std::exception& e) {
      throw Rejection(ReplyCode::kMalformed, fmt::format("{}: {}", what, e.what()));
    }
    std::optional<controllers::TransferFunction> model;
    std::string model_source;
    if (given) {
      model = controllers::TransferFunction{controllers::Polynomial(given->num),
                                            controllers::Polynomial(given->den), given->delay_s};
      model_source = given->source.empty()
                         ? std::string("the model the client sent")
                         : fmt::format("the model {}", sanitize(given->source, 200));
    }
    try {
      p.law = design_axis_learning(ac, config_.period_s(), plan.period_samples, p.params, model,
                                   model_source);
    } catch (const std::exception& e) {
      const std::string m = e.what();
      throw Rejection(
          m.find("rho") != std::string::npos ? ReplyCode::kUnstable : ReplyCode::kOutOfRange,
          fmt::format("{}: {}", what, sanitize(m, kMaxMessage)));
    }
  } else {
    p.law.law = playback_law(config_.period_s(), plan.period_samples);
  }
  if (args.keep && args.iterations == 0)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: keep=1 learns on for the iterations given, and iterations=0 "
                                "learns nothing: give iterations >= 1",
                                what));
  p.run = std::make_unique<id::LearningRun>(
      p.law.law, args.iterations, ac.output.min, ac.output.max, p.start,
      args.keep ? id::LearningMode::kContinuous : id::LearningMode::kUntilConverged);
  p.meta = FeedforwardFile{ac.name,
                           config_.rate_hz,
                           plan.trajectory.kind(),
                           plan.trajectory.amplitude(),
                           plan.trajectory.freq_hz(),
                           args.spec,
                           config_.name,
                           {},
                           component};
  return p;
}

std::string Learner::launch(std::vector<Prepared>& ps, const LearningArgs& args,
                            const PeriodicPlan& plan, std::uint64_t request_id,
                            std::unique_lock<std::mutex>& lock) {
  const auto n = static_cast<std::size_t>(plan.period_samples);
  // The trajectory and the first tables in one go: each plays from the first sample (a table
  // the loop takes a break later starts at the next period boundary).
  Command traj;
  traj.kind = Command::Kind::kTrajectory;
  traj.axis = static_cast<std::uint8_t>(ps[0].axis);
  if (ps.size() > 1) traj.axis2 = static_cast<std::uint8_t>(ps[1].axis);
  traj.id = request_id;
  traj.trajectory = plan.trajectory;
  // A circle's kept table fades in (start_circle): its first copy, 1/kFadePeriods of it.
  const auto fades_in = [&](const Prepared& p) { return ps.size() > 1 && !p.start.empty(); };
  std::vector<std::vector<double>> tables;
  std::vector<std::size_t> axes;
  for (const Prepared& p : ps) {
    tables.push_back(p.start.empty() ? std::vector<double>(n, 0.0)
                                     : scaled(p.start, fades_in(p) ? 1.0 / kFadePeriods : 1.0));
    axes.push_back(p.axis);
  }
  std::vector<const std::vector<double>*> refs;
  for (const auto& t : tables) refs.push_back(&t);
  // The trajectory and the first tables in one command: each plays from the first sample.
  push_with_tables(traj, axes, refs);
  const std::vector<std::uint64_t> first{traj.feedforward.id,
                                         ps.size() > 1 ? traj.feedforward2.id : std::uint64_t{0}};
  for (std::size_t k = 0; k < ps.size(); ++k) {
    Prepared& p = ps[k];
    Axis& a = axes_[p.axis];
    a.run = std::move(p.run);
    a.key = p.key;
    a.kept_meta = p.meta;
    a.partner = ps.size() > 1 ? ps[1 - k].axis : kNoPartner;
    a.fade_in_step = fades_in(p) ? 1 : 0;
    a.fade_in_id = fades_in(p) ? first[k] : 0;
    a.out_min = config_.axes[p.axis].output.min;
    a.out_max = config_.axes[p.axis].output.max;
    a.e.assign(n, 0.0);
    LearningStatus& s = a.status;
    s = LearningStatus{};
    s.state = "learning";
    s.spec = args.spec;
    s.freq_hz = plan.trajectory.freq_hz();
    s.period_samples = plan.period_samples;
    s.cutoff_hz = p.params.cutoff_hz;
    s.gain = p.params.gain;
    s.rho = p.law.convergence.rho;
    s.worst_hz = p.law.convergence.worst_hz;
    s.from_kept = !p.start.empty();
    s.detail =
        args.iterations > 0
            ? fmt::format("iteration 0 ({})", p.start.empty() ? "feedback alone" : "the kept table")
            : "playing the kept table (iterations=0)";
    if (ps.size() > 1)
      s.detail += fmt::format("; the circle's {} with axis {}", p.component == 0 ? "x" : "y",
                              config_.axes[ps[1 - k].axis].name);
    if (fades_in(p))
      s.detail += fmt::format("; the kept table fades in over {} periods", kFadePeriods);
    else
      watch(a, first[k], true);
  }
  lock.unlock();
  cv_.notify_all();
  std::string names = config_.axes[ps[0].axis].name;
  if (ps.size() > 1) names += "," + config_.axes[ps[1].axis].name;
  std::string reply = fmt::format(
      "ok: {} learning {} ({} samples per period at {} Hz, {:.10g} Hz), {} iterations{}", names,
      sanitize(args.spec), plan.period_samples, config_.rate_hz, plan.trajectory.freq_hz(),
      args.iterations, args.keep ? " (kept on: all of them, whatever the error does)" : "");
  for (const Prepared& p : ps) {
    // One axis: ", law; starts from ..."; a circle: "; axis X: law, starts from ..., fading in".
    std::vector<std::string> parts;
    if (args.iterations > 0)
      parts.push_back(fmt::format("Q cut-off {} Hz, gain {}, rho {:.4g} (L from {}, checked on {})",
                                  p.params.cutoff_hz, p.params.gain, p.law.convergence.rho,
                                  p.law.model_source, p.law.check_source));
    if (!p.start.empty()) parts.push_back(fmt::format("starts from the table {}", p.start_source));
    if (fades_in(p)) parts.push_back(fmt::format("fading in over {} periods first", kFadePeriods));
    if (parts.empty()) continue;
    if (ps.size() > 1)
      reply += fmt::format("; axis {}: {}", config_.axes[p.axis].name, fmt::join(parts, ", "));
    else
      reply += fmt::format("{}{}", args.iterations > 0 ? ", " : "; ", fmt::join(parts, "; "));
  }
  if (!plan.note.empty()) reply += "; " + plan.note;
  return reply;
}

std::string Learner::start(std::size_t i, const AxisConfig& ac, const LearningArgs& args,
                           std::uint64_t request_id) {
  const std::string what = fmt::format("start-learning {}", ac.name);
  PeriodicPlan plan;
  try {
    plan = periodic_plan(args.spec, config_.rate_hz, what);
  } catch (const std::exception& e) {
    throw Rejection(ReplyCode::kMalformed, sanitize(e.what(), kMaxMessage));
  }
  if (plan.trajectory.axis_count() != 1)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: '{}' drives two axes: give the second with=AXIS", what,
                                sanitize(args.spec)));
  std::unique_lock lock(mu_);
  std::vector<Prepared> ps;
  ps.push_back(prepare(i, ac, args, args.model, plan, 0, what));
  return launch(ps, args, plan, request_id, lock);
}

std::string Learner::start_circle(std::size_t i, const AxisConfig& ac, std::size_t j,
                                  const AxisConfig& ac2, const LearningArgs& args,
                                  std::uint64_t request_id) {
  const std::string what = fmt::format("start-learning {},{}", ac.name, ac2.name);
  PeriodicPlan plan;
  try {
    plan = periodic_plan(args.spec, config_.rate_hz, what);
  } catch (const std::exception& e) {
    throw Rejection(ReplyCode::kMalformed, sanitize(e.what(), kMaxMessage));
  }
  if (plan.trajectory.axis_count() != 2 || i == j)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: '{}' is not a circle on two axes", what, sanitize(args.spec)));
  std::unique_lock lock(mu_);
  std::vector<Prepared> ps;
  ps.push_back(prepare(i, ac, args, args.model, plan, 0, what));
  ps.push_back(prepare(j, ac2, args, args.model2, plan, 1, what));
  return launch(ps, args, plan, request_id, lock);
}

std::string Learner::stop(std::size_t i, bool fade_out) {
  std::unique_lock lock(mu_);
  std::string text = stop_one(i, fade_out);
  // The circle's other axis: the two learn one trajectory, they stop together.
  const std::size_t j = axes_[i].partner;
  if (j != kNoPartner && axes_[j].partner == i) text += "; " + stop_one(j, fade_out);
  return text;
}

std::string Learner::stop_one(std::size_t i, bool fade_out) {
  Axis& a = axes_[i];
  const int faded_in = std::exchange(a.fade_in_step, 0);  // a fade-in stops where it is
  const std::string& name = config_.axes[i].name;
  std::string text;
  if (a.run && a.run->running()) {
    a.run->stop();
    a.watch = 0;
    finish(i, "stopped",
           "stop-learning: " + learning_end_text(*a.run) +
               (fade_out ? " (fading out)" : " (it plays on until the trajectory ends)"));
    text = fmt::format("ok: {} learning stopped: {}", name, a.status.detail);
  } else {
    text = fmt::format("ok: {} was not learning ({})", name, a.status.state);
  }
  if (fade_out && a.fading) {
    text += "; its table is already fading out";  // a second stop does not start it again
  } else if (fade_out && a.run && !a.run->kept().empty() && !a.status.faded) {
    a.fading = true;
    a.fade_step = faded_in > 0 ? kFadePeriods - faded_in : 0;  // down from the copy playing
    a.fade_id = 0;
    active_.store(true, std::memory_order_release);
    fade(i);
    text += fmt::format("; its table fades out over {} periods", kFadePeriods);
  } else if (fade_out && !a.status.faded) {
    a.status.faded = true;
    a.status.detail += "; no table to fade out";
  }
  return text;
}

void Learner::fade(std::size_t i) {
  Axis& a = axes_[i];
  const Axis::Loop& x = a.loop;
  const auto done = [&] {
    a.fading = false;
    a.fade_step = 0;
    a.fade_id = 0;
    a.status.faded = true;
    a.status.detail += "; the table faded out";
  };
  // One scaled copy per period: the next once the last one has swapped in (or none was pushed).
  if (a.fade_id != 0 && x.sets >= a.sets_pushed && x.active != a.fade_id &&
      x.pending != a.fade_id) {
    done();  // the trajectory ended meanwhile: nothing plays
    return;
  }
  if (a.fade_id != 0 && x.active != a.fade_id) return;
  if (a.fade_step >= kFadePeriods) {
    Command c;
    c.kind = Command::Kind::kClearFeedforward;  // the zero table: no bump
    c.axis = static_cast<std::uint8_t>(i);
    if (producer_->push(c, push_timeout_)) done();
    return;
  }
  ++a.fade_step;
  const double k = 1.0 - static_cast<double>(a.fade_step) / kFadePeriods;
  const std::vector<double> u = scaled(a.run->kept(), k);
  try {
    a.fade_id = hand_over(i, u);
  } catch (const Rejection&) {
    --a.fade_step;  // the ring was full: the same copy again at the next tick
  }
}

void Learner::fade_in(std::size_t i) {
  Axis& a = axes_[i];
  const Axis::Loop& x = a.loop;
  if (x.fault) {  // handle() freezes the learning (and the circle's other axis)
    a.fade_in_step = 0;
    a.event = Axis::Event::kTrip;
    a.cause = x.cause;
    return;
  }
  if (x.sets >= a.sets_pushed && x.active != a.fade_in_id && x.pending != a.fade_in_id) {
    a.fade_in_step = 0;  // the trajectory ended while the table faded in
    a.event = Axis::Event::kEnded;
    return;
  }
  if (x.active != a.fade_in_id) return;  // the copy waits for its period boundary
  const int step = a.fade_in_step + 1;
  std::uint64_t id = 0;
  try {
    id = hand_over(i, scaled(a.run->trial(), static_cast<double>(step) / kFadePeriods));
  } catch (const Rejection&) {
    return;  // the ring was full: the same copy again at the next tick
  }
  if (step < kFadePeriods) {
    a.fade_in_step = step;
    a.fade_in_id = id;
    return;
  }
  // Whole: trial 0 measures it kSettlePeriods after it swaps in.
  a.fade_in_step = 0;
  a.fade_in_id = 0;
  watch(a, id, true);
  const std::size_t cut = a.status.detail.find("; the kept table fades in");
  if (cut != std::string::npos) a.status.detail.resize(cut);
  a.status.detail += "; the kept table faded in";
}

void Learner::on_record(const CycleRecord& r) {
  if (!active_.load(std::memory_order_acquire)) return;
  bool notify = false;
  {
    const std::lock_guard lock(mu_);
    bool any = false;
    for (std::size_t i = 0; i < axes_.size() && i < r.axis_count; ++i) {
      Axis& a = axes_[i];
      if (!a.busy()) continue;
      any = true;
      const AxisRecord& x = r.axes[i];
      a.loop = {x.feedforward_sets, x.feedforward_active_id, x.feedforward_pending_id,
                x.state == AxisState::kFault, x.cause};
      if (a.watch == 0 || a.event != Axis::Event::kNone) continue;
      const std::size_t n = a.e.size();
      if (x.state == AxisState::kFault) {
        a.event = Axis::Event::kTrip;
        a.cause = x.cause;
      } else if (x.feedforward_active_id == a.watch) {
        if (!a.seen) {
          a.seen = true;
          a.measure_period = x.feedforward_period + static_cast<std::uint64_t>(kSettlePeriods) +
                             (a.first_trial ? 1U : 0U);
        }
        if (x.feedforward_period == a.measure_period) {
          if (x.feedforward_index == a.got) {
            a.e[a.got++] = x.sample.error;
            if (a.got == n) a.event = Axis::Event::kPeriod;
          } else {  // a record lost on the way here: measure the next period whole
            a.got = 0;
            ++a.measure_period;
          }
        } else if (x.feedforward_period > a.measure_period) {
          a.got = 0;
          a.measure_period = x.feedforward_period + 1;
        }
      } else if (a.seen ||
                 (x.feedforward_sets >= a.watch_set && x.feedforward_pending_id != a.watch)) {
        // It played and has gone, or the loop took its command and did not keep it: the
        // trajectory ended (stop, set-point, another trajectory, disarm).
        a.event = Axis::Event::kEnded;
      }
      notify = notify || a.event != Axis::Event::kNone;
    }
    if (!any) active_.store(false, std::memory_order_release);
  }
  if (notify) cv_.notify_all();
}

void Learner::finish(std::size_t i, const std::string& state, const std::string& detail) {
  Axis& a = axes_[i];
  const id::LearningRun& run = *a.run;
  LearningStatus& s = a.status;
  s.state = state;
  s.detail = detail;
  s.iterations = run.history();
  s.kept_iteration = run.kept_iteration();
  s.error_start = run.error_start();
  s.error_kept = run.error_kept();
  if (run.kept_iteration() == 0 || run.kept().empty()) return;
  // A table that lowered the error: kept for the next run of this trajectory.
  kept_[a.key] = run.kept();
  if (dir_.empty()) return;
  FeedforwardFile f = a.kept_meta;
  f.table = run.kept();
  try {
    std::filesystem::create_directories(dir_);
    write_feedforward_file(f, file_of(a.key));
    log(fmt::format("learning on axis {}: the table of iteration {} kept in {}",
                    config_.axes[i].name, run.kept_iteration(), file_of(a.key)));
  } catch (const std::exception& e) {
    log(fmt::format("learning on axis {}: the table could not be kept on disk: {}",
                    config_.axes[i].name, e.what()));
  }
}

void Learner::handle(std::size_t i) {
  Axis& a = axes_[i];
  const Axis::Event ev = std::exchange(a.event, Axis::Event::kNone);
  id::LearningRun& run = *a.run;
  const std::string& name = config_.axes[i].name;
  a.watch = 0;
  if (ev == Axis::Event::kTrip) {
    run.trip();
    finish(i, "stopped",
           fmt::format("{} ({} trip): the loop dropped the table", learning_end_text(run),
                       to_string(a.cause)));
    // A circle with one axis tripped is no circle: the other axis's learning freezes too (its
    // kept table plays on until its trajectory ends).
    const std::size_t j = a.partner;
    if (j != kNoPartner && axes_[j].partner == i && axes_[j].run && axes_[j].run->running()) {
      Axis& b = axes_[j];
      b.run->stop();
      b.watch = 0;
      b.event = Axis::Event::kNone;
      finish(j, "stopped",
             fmt::format("axis {} of the circle tripped ({}): {}", config_.axes[i].name,
                         to_string(a.cause), learning_end_text(*b.run)));
    }
    return;
  }
  if (ev == Axis::Event::kEnded) {
    run.stop();
    finish(i, "stopped",
           fmt::format("the trajectory ended (stop-trajectory, a set-point, another trajectory "
                       "or a disarm) in iteration {}: the table of iteration {} kept",
                       run.end_iteration(), run.kept_iteration()));
    return;
  }
  const bool more = run.observe(a.e);
  a.status.iterations = run.history();
  a.status.kept_iteration = run.kept_iteration();
  if (more) {
    try {
      watch(a, hand_over(i, run.trial()), false);
      a.status.detail = fmt::format("iteration {}", run.trial_iteration());
    } catch (const Rejection& r) {
      run.stop();
      finish(i, "stopped", fmt::format("{}: {}", learning_end_text(run), r.what()));
    }
    return;
  }
  // Ended: the kept table plays on (the last trial's was undone: the kept one again, or none).
  if (run.end() == id::LearningEnd::kRose && run.kept().empty()) {
    Command c;
    c.kind = Command::Kind::kClearFeedforward;
    c.axis = static_cast<std::uint8_t>(i);
    if (!producer_->push(c, push_timeout_))
      log(fmt::format("learning on axis {}: the undone table could not be cleared", name));
  } else if (run.end() == id::LearningEnd::kRose) {
    try {
      (void)hand_over(i, run.kept());
    } catch (const Rejection& r) {
      log(fmt::format("learning on axis {}: the kept table could not be handed back: {}", name,
                      r.what()));
    }
  }
  finish(i, "converged", learning_end_text(run));
}

void Learner::release() {
  for (Axis& a : axes_) {
    const Axis::Loop& x = a.loop;
    a.owned.remove_if([&](const Table& t) {
      return t.set_number <= x.sets && t.id != x.active && t.id != x.pending;
    });
  }
}

void Learner::main() {
  std::unique_lock lock(mu_);
  while (!quit_) {
    cv_.wait_for(lock, std::chrono::milliseconds(20));
    if (quit_) break;
    for (std::size_t i = 0; i < axes_.size(); ++i)
      if (axes_[i].run && axes_[i].event != Axis::Event::kNone) handle(i);
    for (std::size_t i = 0; i < axes_.size(); ++i)
      if (axes_[i].fading) fade(i);
    for (std::size_t i = 0; i < axes_.size(); ++i)
      if (axes_[i].fade_in_step > 0 && axes_[i].run && axes_[i].run->running()) fade_in(i);
    release();
  }
}

LearningStatus Learner::status(std::size_t i) const {
  const std::lock_guard lock(mu_);
  LearningStatus s = axes_.at(i).status;
  if (axes_[i].run && axes_[i].run->running()) s.iterations = axes_[i].run->history();
  return s;
}

std::size_t Learner::tables_owned() const {
  const std::lock_guard lock(mu_);
  std::size_t n = 0;
  for (const Axis& a : axes_) n += a.owned.size();
  return n;
}

}  // namespace nanoloop::daemon::dds
