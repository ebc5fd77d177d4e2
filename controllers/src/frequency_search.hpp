#pragma once
// Private to controllers/src: the one-dimensional searches the loop analyses share (the
// continuous loop in analysis.cpp, the sampled loop in sampled_loop.cpp). Frequencies are > 0 and
// span decades, so both search on log w.

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

namespace nanoloop::controllers::detail {

/// Bisection on log w; f changes sign between lo and hi, flo = f(lo).
template <class F>
double bisect_log(F f, double lo, double hi, double flo) {
  for (int i = 0; i < 80; ++i) {
    const double mid = std::sqrt(lo * hi);
    const double fm = f(mid);
    if ((fm > 0) == (flo > 0)) {
      lo = mid;
      flo = fm;
    } else {
      hi = mid;
    }
    if (hi / lo < 1.0 + 1e-12) break;
  }
  return std::sqrt(lo * hi);
}

/// Golden-section search for the maximum of f on [lo, hi], on log w: (w, f(w)).
template <class F>
std::pair<double, double> golden_max_log(F f, double lo, double hi) {
  const double g = (std::sqrt(5.0) - 1.0) / 2.0;
  double a = std::log(lo), b = std::log(hi);
  double c = b - g * (b - a), d = a + g * (b - a);
  double fc = f(std::exp(c)), fd = f(std::exp(d));
  for (int i = 0; i < 100 && b - a > 1e-10; ++i) {
    if (fc > fd) {
      b = d;
      d = c;
      fd = fc;
      c = b - g * (b - a);
      fc = f(std::exp(c));
    } else {
      a = c;
      c = d;
      fc = fd;
      d = a + g * (b - a);
      fd = f(std::exp(d));
    }
  }
  const double w = std::exp((a + b) / 2.0);
  return {w, f(w)};
}

/// The peak of mag_db over the grid w, refined between the grid points around it: (peak, w).
template <class F>
std::pair<double, double> peak_on_grid(F mag_db, const std::vector<double>& w) {
  std::size_t best = 0;
  double bv = -std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < w.size(); ++i) {
    const double v = mag_db(w[i]);
    if (v > bv) {
      bv = v;
      best = i;
    }
  }
  const double lo = w[best > 0 ? best - 1 : 0], hi = w[std::min(best + 1, w.size() - 1)];
  const auto [wp, vp] = golden_max_log(mag_db, lo, hi);
  return vp >= bv ? std::pair{vp, wp} : std::pair{bv, w[best]};
}

}  // namespace nanoloop::controllers::detail
