#pragma once
// Truth for the identification tests: the simulator's own plants (hal), run in a loop with the
// same order of operations as nanoloopd (read y, u = C(0 - y) + d, write u), and the exact
// frequency response of the discrete plant those models step.
//
// Exact discrete response of hal::DelayedLti (delayed_lti.hpp):
//   x[k+1] = Phi x[k] + Gamma0 u[k-d] + Gamma1 u[k-d-1],   y[k] = C x[k]
//   =>  H(z) = C (z I - Phi)^-1 (Gamma0 z^-d + Gamma1 z^-(d+1)),   z = e^{jwT}.
// In periodic steady state the DFT of one period of y at bin k is exactly H(e^{j 2 pi k / N})
// times that of u: this is the value a periodic estimator must return.

#include <Eigen/Dense>
#include <cmath>
#include <complex>
#include <cstdint>
#include <functional>
#include <numbers>
#include <random>
#include <vector>

#include "nanoloop/controllers/discrete.hpp"
#include "nanoloop/hal/delayed_lti.hpp"

namespace nanoloop::controllers::ident::test {

using Complex = std::complex<double>;
constexpr double kPi = std::numbers::pi;

inline Complex discrete_response(const hal::DelayedLti& p, double w_rad_s) {
  const double T = p.dt_s();
  const Complex z = std::polar(1.0, w_rad_s * T);
  const int n = p.order();
  const Eigen::MatrixXcd M = z * Eigen::MatrixXcd::Identity(n, n) - p.phi().cast<Complex>();
  const int d = p.delay().whole_samples;
  const Eigen::VectorXcd b = p.gamma0().cast<Complex>() * std::pow(z, -d) +
                             p.gamma1().cast<Complex>() * std::pow(z, -(d + 1));
  const Eigen::VectorXcd x = M.partialPivLu().solve(b);
  return (p.c().cast<Complex>() * x)(0);
}

struct Record {
  std::vector<double> d, u, y;
};

/// The plant as the loop sees it: output() before the cycle's u, then step(u).
struct PlantIo {
  std::function<double()> output;
  std::function<void(double)> step;
};

/// White Gaussian noise per sample (std::mt19937_64(seed)): on the measurement (sensor) and/or
/// added to the plant input after u is recorded (a force disturbance the loop does not see).
struct Noise {
  double sensor_rms = 0.0;
  double process_rms = 0.0;
  std::uint64_t seed = 1;
};

/// n cycles of: y = output() + sensor noise; u = C(0 - y) + d[k] (C absent: open loop,
/// u = d[k]); step(u + process noise). Records d, u, y.
inline Record run_loop(const PlantIo& plant, RuntimeController* controller,
                       const std::function<double(long)>& excitation, long n, Noise noise) {
  Record r;
  r.d.resize(static_cast<std::size_t>(n));
  r.u.resize(static_cast<std::size_t>(n));
  r.y.resize(static_cast<std::size_t>(n));
  std::mt19937_64 rng(noise.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (long k = 0; k < n; ++k) {
    const auto i = static_cast<std::size_t>(k);
    const double y =
        plant.output() + (noise.sensor_rms > 0.0 ? noise.sensor_rms * normal(rng) : 0.0);
    const double d = excitation(k);
    const double u = (controller != nullptr ? controller->step(0.0, y) : 0.0) + d;
    plant.step(u + (noise.process_rms > 0.0 ? noise.process_rms * normal(rng) : 0.0));
    r.d[i] = d;
    r.u[i] = u;
    r.y[i] = y;
  }
  return r;
}

}  // namespace nanoloop::controllers::ident::test
