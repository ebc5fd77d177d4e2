#pragma once
// Helpers for the plant tests: the exact frequency response of a sampled continuous plant, and
// a sine-fit measurement of a simulated plant through the backend's channels.
//
// What is exact and what is approximate. A DAC holds u[k] over [kT, (k+1)T): the held signal is
// the sampled one convolved with a one-sample rectangle, whose transform divided by T is
//     H0(jw) = e^{-jwT/2} sin(wT/2) / (wT/2).
// The plant G(jw) e^{-jw tau} filters it and the ADC samples the output at kT, which folds every
// image w + n ws back onto w (Poisson summation). The discrete response from u[k] to y[k] is
// therefore exactly
//     Gd(e^{jwT}) = sum_n G(j w_n) e^{-j w_n tau} H0(j w_n),   w_n = w + n ws,  ws = 2 pi / T.
// The n = 0 term, G(jw) e^{-jw tau} H0(jw), is the continuous model with its delay times the
// ZOH's known factor (its phase is the half-sample delay of paper 002 eq 3). The images n != 0 are
// the only difference between the sampled and the continuous plant; for a plant that rolls off
// as 1/w^2 the n-th image is about (w / |w_n|)^3 of the main term, 2.4 (f/fs)^3 in sum, i.e.
// 0.25 % at fs/10. image_bound() computes the triangle-inequality bound of the sum exactly.

#include <Eigen/Dense>
#include <cmath>
#include <complex>
#include <functional>
#include <numbers>
#include <vector>

#include "nanoloop/hal/backend.hpp"

namespace nanoloop::hal::test {

using Complex = std::complex<double>;
/// G(jw) e^{-jw tau}, the continuous model with its dead time.
using Model = std::function<Complex(double w_rad_s)>;

inline Complex zoh_factor(double w_rad_s, double T) {
  const double x = w_rad_s * T / 2.0;
  return std::polar(x == 0.0 ? 1.0 : std::sin(x) / x, -x);
}

/// The n = 0 term: continuous model with delay times the ZOH factor.
inline Complex continuous_with_zoh(const Model& g, double w_rad_s, double T) {
  return g(w_rad_s) * zoh_factor(w_rad_s, T);
}

/// The exact discrete response (images up to |n| = images; the tail falls as 1/n^3).
inline Complex sampled_response(const Model& g, double w_rad_s, double T, int images = 4000) {
  const double ws = 2.0 * std::numbers::pi / T;
  Complex sum = 0.0;
  // Smallest terms first, to keep the rounding of the sum at the level of the main term.
  for (int m = images; m >= 1; --m) {
    for (const int n : {m, -m}) {
      const double wn = w_rad_s + n * ws;
      sum += g(wn) * zoh_factor(wn, T);
    }
  }
  return sum + continuous_with_zoh(g, w_rad_s, T);
}

/// sum_{n != 0} |image n| / |main term|: how far the sampled plant can be from the n = 0 term.
inline double image_bound(const Model& g, double w_rad_s, double T, int images = 4000) {
  const double ws = 2.0 * std::numbers::pi / T;
  double sum = 0.0;
  for (int m = images; m >= 1; --m) {
    for (const int n : {m, -m}) {
      const double wn = w_rad_s + n * ws;
      sum += std::abs(g(wn) * zoh_factor(wn, T));
    }
  }
  return sum / std::abs(continuous_with_zoh(g, w_rad_s, T));
}

/// The free response the fit must absorb, besides the steady-state sine.
enum class Drift {
  kNone,   ///< stable plant, transients left to kDecay during the settling time
  kRamp,   ///< double pole at z = 1 (a mass): a + b k
  kDecay,  ///< poles at z = 1 and z = rho (viscous friction): a + c rho^k
};

struct SineRun {
  std::size_t output = 0;  ///< channel index driven
  std::size_t input = 0;   ///< channel index measured
  double amplitude = 1.0;
  double f_hz = 1.0;
  double settle_s = 0.0;
  double window_s = 1.0;  ///< an integer number of periods
  Drift drift = Drift::kNone;
  double rho = 0.0;  ///< for Drift::kDecay
};

/// Opens the backend, drives u[k] = A sin(w k T) on one output (others at 0), reads y[k] before
/// writing u[k] (the loop's order), and least-squares fits y = Re(H) A sin + Im(H) A cos (+ the
/// drift terms) over the window. Returns H. With an integer number of periods in the window and
/// the exact drift model the fit has no bias: it is the steady-state response.
inline Complex measure_response(Backend& b, const SineRun& run) {
  const double T = b.sample_period_s();
  const double w = 2.0 * std::numbers::pi * run.f_hz;
  const auto settle = static_cast<long>(std::llround(run.settle_s / T));
  const auto window = static_cast<long>(std::llround(run.window_s / T));
  std::vector<Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  b.open();
  const int cols = run.drift == Drift::kNone ? 2 : 4;
  Eigen::MatrixXd X(window, cols);
  Eigen::VectorXd y(window);
  for (long k = 0; k < settle + window; ++k) {
    if (!b.read_inputs(in).ok()) throw std::runtime_error("read_inputs failed");
    const double theta = w * static_cast<double>(k) * T;
    if (k >= settle) {
      const long i = k - settle;
      y(i) = in[run.input].value;
      X(i, 0) = run.amplitude * std::sin(theta);
      X(i, 1) = run.amplitude * std::cos(theta);
      if (run.drift == Drift::kRamp) {
        X(i, 2) = 1.0;
        X(i, 3) = static_cast<double>(i) / static_cast<double>(window);
      } else if (run.drift == Drift::kDecay) {
        X(i, 2) = 1.0;
        X(i, 3) = std::pow(run.rho, static_cast<double>(i));
      }
    }
    out[run.output] = run.amplitude * std::sin(theta);
    if (!b.write_outputs(out).ok()) throw std::runtime_error("write_outputs failed");
  }
  b.close();
  const Eigen::VectorXd c = X.colPivHouseholderQr().solve(y);
  return {c(0), c(1)};
}

inline double phase_deg(Complex z) { return std::arg(z) * 180.0 / std::numbers::pi; }
inline double mag_db(Complex z) { return 20.0 * std::log10(std::abs(z)); }

}  // namespace nanoloop::hal::test
