// Design time: notch and low-pass sections, their prewarped Tustin discretization, the series
// connection with a discrete controller, and the automatic placement of notches on a plant's
// lightly damped modes. Throws std::invalid_argument; nothing here runs on the RT thread (the
// composed block is stepped by RuntimeController like any other).
#include "nanoloop/controllers/filters.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "nanoloop/controllers/detail/fail.hpp"

namespace nanoloop::controllers {

namespace {

using detail::fail;

constexpr double kTwoPi = 2.0 * std::numbers::pi;

}  // namespace

std::string FilterSection::describe() const {
  std::ostringstream os;
  os.precision(4);
  if (kind == Kind::kNotch)
    os << "notch " << f_hz << " Hz, " << depth_db << " dB deep, " << width_hz << " Hz wide";
  else
    os << "low-pass " << f_hz << " Hz, zeta " << zeta;
  return os.str();
}

void validate(const FilterSection& f, double dt_s, const std::string& name) {
  if (!std::isfinite(dt_s) || !(dt_s > 0.0))
    fail(name, ": loop period must be > 0 (got ", dt_s, ")");
  const double nyquist_hz = 0.5 / dt_s;
  if (!std::isfinite(f.f_hz) || !(f.f_hz > 0.0) || !(f.f_hz < nyquist_hz))
    fail(name, ".f-hz = ", f.f_hz, ": must lie in (0, ", nyquist_hz,
         ") Hz, below the loop's Nyquist frequency");
  if (f.kind == FilterSection::Kind::kNotch) {
    if (!std::isfinite(f.depth_db) || !(f.depth_db > 0.0) || f.depth_db > 120.0)
      fail(name, ".depth-db = ", f.depth_db, ": must lie in (0, 120] dB (the attenuation at f-hz)");
    if (!std::isfinite(f.width_hz) || !(f.width_hz > 0.0) || !(f.width_hz < 2.0 * f.f_hz))
      fail(name, ".width-hz = ", f.width_hz, ": must lie in (0, 2 f-hz = ", 2.0 * f.f_hz,
           ") Hz (the -3 dB band; its pole damping width / (2 f) must stay below 1)");
  } else {
    if (!std::isfinite(f.zeta) || !(f.zeta > 0.0) || f.zeta > 10.0)
      fail(name, ".zeta = ", f.zeta, ": must lie in (0, 10]");
  }
}

TransferFunction prototype(const FilterSection& f) {
  const double w = kTwoPi * f.f_hz;
  if (f.kind == FilterSection::Kind::kNotch) {
    const double zeta_p = f.width_hz / (2.0 * f.f_hz);
    const double zeta_z = zeta_p * std::pow(10.0, -f.depth_db / 20.0);
    return {Polynomial::descending({1.0, 2.0 * zeta_z * w, w * w}),
            Polynomial::descending({1.0, 2.0 * zeta_p * w, w * w})};
  }
  return {Polynomial{w * w}, Polynomial::descending({1.0, 2.0 * f.zeta * w, w * w})};
}

StateSpace discretize(const FilterSection& f, double dt_s) {
  validate(f, dt_s, "filter");
  return tustin(realize(prototype(f)), dt_s, kTwoPi * f.f_hz);
}

RuntimeCoefficients with_filters(const RuntimeCoefficients& controller,
                                 const std::vector<FilterSection>& filters) {
  if (filters.empty()) return controller;
  StateSpace sys = to_state_space(controller);  // inputs (ref, meas), output u_c
  for (std::size_t i = 0; i < filters.size(); ++i) {
    validate(filters[i], controller.dt_s, "filters[" + std::to_string(i) + "]");
    const StateSpace f = discretize(filters[i], controller.dt_s);
    const int n = sys.order(), m = f.order();
    if (n + m > kMaxRuntimeOrder)
      fail("filters: the controller (order ", controller.n, ") with ", filters.size(),
           " filter sections has order ", controller.n + 2 * static_cast<int>(filters.size()),
           ", above kMaxRuntimeOrder = ", kMaxRuntimeOrder, "; use fewer sections");
    // x_f+ = Af x_f + Bf (C x + D w),  u = Cf x_f + Df (C x + D w)
    StateSpace s;
    s.dt_s = sys.dt_s;
    s.A = Eigen::MatrixXd::Zero(n + m, n + m);
    s.A.topLeftCorner(n, n) = sys.A;
    s.A.bottomLeftCorner(m, n) = f.B * sys.C;
    s.A.bottomRightCorner(m, m) = f.A;
    s.B.resize(n + m, sys.inputs());
    s.B.topRows(n) = sys.B;
    s.B.bottomRows(m) = f.B * sys.D;
    s.C.resize(1, n + m);
    s.C.leftCols(n) = f.D(0, 0) * sys.C;
    s.C.rightCols(m) = f.C;
    s.D = f.D(0, 0) * sys.D;
    sys = std::move(s);
  }
  return to_runtime(sys, controller.limits);
}

std::vector<FilterSection> auto_notches(const TransferFunction& plant, double above_hz, double dt_s,
                                        const AutoNotchOptions& opt) {
  const double nyquist_hz = 0.5 / dt_s;
  // Roots of the denominator with s scaled to O(1): the papers' modal sums span many decades.
  const Polynomial& den = plant.den();
  const int n = den.degree();
  if (n < 2) return {};
  const double scale = den[0] != 0.0 ? std::pow(std::abs(den[0] / den.leading()), 1.0 / n) : 1.0;
  struct Mode {
    double f_hz, zeta;
  };
  std::vector<Mode> pairs;
  for (const Complex& r : den.scaled_argument(scale).roots()) {
    if (r.imag() <= 0.0) continue;  // one of each conjugate pair
    const Complex p = r * scale;
    const double w = std::abs(p);
    pairs.push_back({w / kTwoPi, -p.real() / w});
  }
  std::sort(pairs.begin(), pairs.end(),
            [](const Mode& a, const Mode& b) { return a.f_hz < b.f_hz; });
  std::vector<Mode> modes;
  for (std::size_t k = opt.skip_first_mode ? 1 : 0; k < pairs.size(); ++k) {
    const Mode& m = pairs[k];
    if (m.zeta >= 0.0 && m.zeta < opt.zeta_max && m.f_hz > above_hz && m.f_hz < nyquist_hz)
      modes.push_back(m);
  }
  std::vector<FilterSection> out;
  std::size_t i = 0;
  while (i < modes.size()) {
    // Group the modes within half a width of the group's first one.
    std::size_t j = i + 1;
    double zeta_min = modes[i].zeta;
    while (j < modes.size() &&
           modes[j].f_hz - modes[i].f_hz < 0.5 * opt.width_ratio * modes[i].f_hz) {
      zeta_min = std::min(zeta_min, modes[j].zeta);
      ++j;
    }
    const double f = 0.5 * (modes[i].f_hz + modes[j - 1].f_hz);
    const double depth = std::clamp(20.0 * std::log10(1.0 / (2.0 * std::max(zeta_min, 1e-9))),
                                    opt.min_depth_db, opt.max_depth_db);
    const double width = std::min(opt.width_ratio * f + (modes[j - 1].f_hz - modes[i].f_hz),
                                  std::min(1.9 * f, 2.0 * (nyquist_hz - f)));
    if (f < nyquist_hz) out.push_back(FilterSection::notch(f, depth, width));
    i = j;
  }
  return out;
}

}  // namespace nanoloop::controllers
