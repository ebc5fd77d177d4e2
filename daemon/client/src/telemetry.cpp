#include "nanoloop/daemon/client/telemetry.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace nanoloop::daemon::client {

void SequenceTracker::observe(std::uint64_t seq) noexcept {
  ++received_;
  if (!first_) {
    first_ = seq;
    last_ = seq;
    return;
  }
  if (seq > *last_) {
    if (seq != *last_ + 1) {
      lost_ += seq - *last_ - 1;
      ++gaps_;
    }
  } else {
    ++backwards_;  // restarted daemon or reordering: count from here
  }
  last_ = seq;
}

std::optional<std::size_t> TelemetryRecord::axis_index(const std::string& name) const {
  for (std::size_t i = 0; i < axis_names_.size(); ++i)
    if (axis_names_[i] == name) return i;
  return std::nullopt;
}

bool TelemetryRecord::push(std::uint64_t seq, double t_s, const AxisValues* axes,
                           std::size_t n_axes, std::uint64_t due_ns) {
  if (n_axes != axis_count()) return false;
  seq_.push_back(seq);
  t_s_.push_back(t_s);
  due_ns_.push_back(due_ns);
  for (std::size_t a = 0; a < n_axes; ++a) {
    values_.insert(values_.end(), {axes[a].reference, axes[a].measurement, axes[a].error,
                                   axes[a].output, axes[a].excitation});
    state_.push_back(static_cast<std::uint8_t>(axes[a].state));  // the enum's value (0..3)
    active_.push_back(axes[a].excitation_active ? 1 : 0);
  }
  return true;
}

void TelemetryRecord::append(TelemetryRecord&& o) {
  if (o.empty()) return;
  if (empty()) {
    *this = std::move(o);
    return;
  }
  if (o.axis_names_ != axis_names_) return;  // another daemon's layout: not ours to mix in
  seq_.insert(seq_.end(), o.seq_.begin(), o.seq_.end());
  t_s_.insert(t_s_.end(), o.t_s_.begin(), o.t_s_.end());
  due_ns_.insert(due_ns_.end(), o.due_ns_.begin(), o.due_ns_.end());
  values_.insert(values_.end(), o.values_.begin(), o.values_.end());
  state_.insert(state_.end(), o.state_.begin(), o.state_.end());
  active_.insert(active_.end(), o.active_.begin(), o.active_.end());
}

void TelemetryRecord::drop_front(std::size_t k) {
  k = std::min(k, size());
  const auto n = static_cast<std::ptrdiff_t>(k);
  const auto na = static_cast<std::ptrdiff_t>(axis_count());
  seq_.erase(seq_.begin(), seq_.begin() + n);
  t_s_.erase(t_s_.begin(), t_s_.begin() + n);
  due_ns_.erase(due_ns_.begin(), due_ns_.begin() + n);
  values_.erase(values_.begin(), values_.begin() + n * na * static_cast<std::ptrdiff_t>(kFields));
  state_.erase(state_.begin(), state_.begin() + n * na);
  active_.erase(active_.begin(), active_.begin() + n * na);
}

void TelemetryRecord::truncate(std::size_t n) {
  if (n >= size()) return;
  seq_.resize(n);
  t_s_.resize(n);
  due_ns_.resize(n);
  values_.resize(n * axis_count() * kFields);
  state_.resize(n * axis_count());
  active_.resize(n * axis_count());
}

AxisValues TelemetryRecord::axis(std::size_t k, std::size_t a) const noexcept {
  return {reference(k, a),
          measurement(k, a),
          error(k, a),
          output(k, a),
          static_cast<nanoloop_msg_AxisState>(state(k, a)),
          excitation(k, a),
          excitation_active(k, a)};
}

SequenceTracker TelemetryRecord::sequence() const noexcept {
  SequenceTracker s;
  for (const std::uint64_t q : seq_) s.observe(q);
  return s;
}

void write_csv(const TelemetryRecord& r, const std::string& path,
               const std::vector<std::string>& axes, const std::vector<std::string>& comments) {
  std::vector<std::size_t> idx;
  if (axes.empty()) {
    for (std::size_t a = 0; a < r.axis_count(); ++a) idx.push_back(a);
  } else {
    for (const std::string& n : axes) {
      const auto i = r.axis_index(n);
      if (!i)
        throw std::runtime_error(fmt::format("no axis '{}' in the telemetry (axes: {})", n,
                                             fmt::join(r.axis_names(), ", ")));
      idx.push_back(*i);
    }
  }
  const bool to_stdout = path == "-";
  std::FILE* f = to_stdout ? stdout : std::fopen(path.c_str(), "w");
  if (f == nullptr)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
  fmt::memory_buffer buf;
  // Names first, '_' not '.': as numpy's genfromtxt(names=True) reads them (simulate_command.cpp).
  fmt::format_to(std::back_inserter(buf), "seq,t_s");
  for (const std::size_t a : idx)
    fmt::format_to(std::back_inserter(buf),
                   ",{0}_reference,{0}_measurement,{0}_error,{0}_output,{0}_state",
                   r.axis_names()[a]);
  buf.push_back('\n');
  for (const std::string& c : comments) fmt::format_to(std::back_inserter(buf), "# {}\n", c);
  bool ok = true;
  for (std::size_t k = 0; k < r.size() && ok; ++k) {
    // {} is the shortest representation that reads back exactly (fmt's Dragonbox), and fast.
    fmt::format_to(std::back_inserter(buf), "{},{}", r.seq(k), r.t_s(k));
    for (const std::size_t a : idx)
      fmt::format_to(std::back_inserter(buf), ",{},{},{},{},{}", r.reference(k, a),
                     r.measurement(k, a), r.error(k, a), r.output(k, a),
                     static_cast<unsigned>(r.state(k, a)));
    buf.push_back('\n');
    if (buf.size() > (1U << 20)) {
      ok = std::fwrite(buf.data(), 1, buf.size(), f) == buf.size();
      buf.clear();
    }
  }
  if (ok && buf.size() > 0) ok = std::fwrite(buf.data(), 1, buf.size(), f) == buf.size();
  int err = ok ? 0 : errno;
  if ((to_stdout ? std::fflush(f) : std::fclose(f)) != 0 && err == 0) err = errno;
  if (!ok || err != 0)
    throw std::runtime_error(fmt::format("cannot write {}: {}",
                                         to_stdout ? std::string("standard output") : path,
                                         std::strerror(err)));
}

// ---- ExcitationCapture ------------------------------------------------------------------------

namespace {
constexpr std::size_t kAlignSamples = 64;  // active samples compared when the start was lost
}  // namespace

ExcitationCapture::ExcitationCapture(std::size_t axis, std::vector<double> expected)
    : axis_(axis), expected_(std::move(expected)) {
  d_.assign(expected_.size(), 0.0);
  u_.assign(expected_.size(), 0.0);
  y_.assign(expected_.size(), 0.0);
  valid_.assign(expected_.size(), 0);
  if (expected_.empty()) done_ = true;
}

std::uint64_t ExcitationCapture::lost() const noexcept {
  std::uint64_t n = 0;
  for (std::uint64_t k = 0; k < length_; ++k)
    if (valid_[k] == 0) ++n;
  return n;
}

void ExcitationCapture::add(const TelemetryRecord& r) {
  if (axis_ >= r.axis_count()) return;
  for (std::size_t k = 0; k < r.size() && !done_; ++k) {
    const std::uint64_t seq = r.seq(k);
    const AxisValues v = r.axis(k, axis_);
    if (s0_) {
      place(seq, r.t_s(k), v);
      continue;
    }
    if (pending_.empty() && !v.excitation_active) {
      prev_ = seq;
      prev_inactive_ = true;
      continue;
    }
    pending_.push_back({seq, r.t_s(k), v});
    if (prev_ && prev_inactive_ && *prev_ + 1 == pending_.front().seq)
      s0_ = pending_.front().seq;
    else if (pending_.size() >= kAlignSamples || !v.excitation_active)
      align();
    if (s0_) {
      std::vector<Pending> p = std::move(pending_);
      pending_.clear();
      for (const Pending& q : p) place(q.seq, q.t_s, q.v);
    }
  }
}

// The run's first samples were lost: sample 0 is at most (first active seq - the newest seq seen
// before it) earlier. The offsets k at which every pending d equals the run's own.
void ExcitationCapture::align() {
  const std::uint64_t first = pending_.front().seq;
  const std::uint64_t max_k = std::min<std::uint64_t>(
      prev_ && *prev_ < first ? first - *prev_ - 1 : first, expected_.size() - 1);
  double peak = 0.0;
  for (double e : expected_) peak = std::max(peak, std::abs(e));
  const double tol = 1e-9 * peak;
  std::vector<std::uint64_t> fits;
  for (std::uint64_t k = 0; k <= max_k; ++k) {
    bool ok = true;
    for (const Pending& p : pending_) {
      if (!p.v.excitation_active) break;  // the run ended in the pending samples
      const std::uint64_t n = k + (p.seq - first);
      if (n >= expected_.size() || std::abs(expected_[n] - p.v.excitation) > tol) {
        ok = false;
        break;
      }
    }
    if (ok) fits.push_back(k);
  }
  if (fits.size() == 1) {
    s0_ = first - fits[0];
  } else {
    ambiguous_ = true;  // none (not this run's signal) or several: cannot place it
    done_ = true;
    ended_early_ = true;
  }
}

void ExcitationCapture::place(std::uint64_t seq, double t_s, const AxisValues& v) {
  if (seq < *s0_) return;  // before the run (reordered)
  const std::uint64_t n = seq - *s0_;
  const std::uint64_t size = expected_.size();
  if (n >= size) {  // past the run: everything in it is decided
    length_ = size;
    done_ = true;
    return;
  }
  if (v.state == nanoloop_msg_FAULT ||
      !v.excitation_active) {  // a trip, or a stop's fade: the run ended
    tripped_ = v.state == nanoloop_msg_FAULT;
    ended_early_ = true;
    done_ = true;
    length_ = n;
    end_t_s_ = t_s;
    return;
  }
  d_[n] = v.excitation;
  u_[n] = v.output;
  y_[n] = v.measurement;
  valid_[n] = v.state == nanoloop_msg_RUNNING ? 1 : 0;
  length_ = std::max(length_, n + 1);
  end_t_s_ = t_s;
  if (length_ == size) done_ = true;
}

IdentRecord ExcitationCapture::record(double rate_hz) const {
  IdentRecord r;
  r.rate_hz = rate_hz;
  const auto n = static_cast<std::ptrdiff_t>(length_);
  r.d.assign(d_.begin(), d_.begin() + n);
  r.u.assign(u_.begin(), u_.begin() + n);
  r.y.assign(y_.begin(), y_.begin() + n);
  r.valid.assign(valid_.begin(), valid_.begin() + n);
  return r;
}

}  // namespace nanoloop::daemon::client
