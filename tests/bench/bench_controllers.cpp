// RuntimeController::step() cost for each design of the papers, discretized (Tustin) at the
// 50 kHz loop rate of paper 000. At 50 kHz a cycle has 20 us for everything; this shows what the
// controller takes of it.
//
// Run: bench_controllers (prints the machine line, then ns per step for each design).

#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>

#include "nanoloop/controllers/damping_injection.hpp"
#include "nanoloop/controllers/discrete.hpp"

namespace nanoloop::controllers {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kT_s = 1.0 / 50e3;

TransferFunction integrator(double k) { return {Polynomial{k}, Polynomial{0.0, 1.0}}; }

// paper 000 eqs (1), (4)-(7): FSM plant K = 12.45, w0 = 130.1 rad/s, zeta = 0.06, fc = 400 Hz.
// taming_rad_s > 0 replaces ki/s by ki/(s + taming_rad_s) (paper 000 tames I below 1 Hz).
TwoDof pid_alpha(double alpha, double taming_rad_s = 0.0) {
  constexpr double K = 12.45;
  constexpr double w0 = 130.1;
  constexpr double zeta = 0.06;
  const TransferFunction g(Polynomial{K * w0},
                           Polynomial::descending({1.0, 2.0 * zeta * w0, w0 * w0}));
  const double wc = 2.0 * kPi * 400.0;
  const double kp = 1.0 / (alpha * std::abs(g.at(wc)));  // eq (4)
  const double kd = kp * alpha / wc;                     // eq (5)
  const double ki = kp * wc / (alpha * alpha);           // eq (7)
  const double wt = alpha * wc;                          // eq (6)
  const TransferFunction i_part(Polynomial{ki}, Polynomial{taming_rad_s, 1.0});
  return TwoDof::one_dof(TransferFunction::gain(kp) + i_part +
                         TransferFunction(Polynomial{0.0, kd}, Polynomial{1.0, 1.0 / wt}));
}

// paper 002 eqs (20)-(21)
TwoDof pi2d() {
  return TwoDof::tracking_damping(
      {Polynomial::descending({2480.0, 2.41e6}), Polynomial::descending({1.0, 0.0, 0.0})},
      {Polynomial::descending({7812.0, -6.01e7}), Polynomial::descending({1.0, 1.28e4, 8.554e7})});
}

// paper 002 eq (24)
TwoDof ppf() {
  return TwoDof::tracking_positive_feedback(
      integrator(973.2), {Polynomial{3.689e7}, Polynomial::descending({1.0, 1.062e4, 3.977e7})});
}

// paper 002 eq (25)
TwoDof pvpf() {
  return TwoDof::tracking_positive_feedback(integrator(1771.0),
                                            {Polynomial::descending({-9450.0, 7.123e7}),
                                             Polynomial::descending({1.0, 1.298e4, 9.687e7})});
}

// paper 001 (damping injection, Fig. 6), section V design: m = 1.5 kg, zeta = 1, A = 15,
// vmax = 2, emax = 0.1. The design's TwoDof shares C's denominator (order 2, one virtual mass).
TwoDof damping_injection() {
  return design_damping_injection({1.5, 1.0, 15.0, 2.0, 0.1}).two_dof();
}

// Inputs that change every call (a 100 Hz reference, a lagging measurement with a little
// ripple), precomputed so the loop measures step() and not std::sin.
struct Inputs {
  static constexpr int kCount = 500;  // one 100 Hz period at 50 kHz
  double ref[kCount];
  double meas[kCount];
  Inputs() {
    for (int i = 0; i < kCount; ++i) {
      const double ph = 2.0 * kPi * i / kCount;
      ref[i] = 1e-3 * std::sin(ph);
      meas[i] = 0.98e-3 * std::sin(ph - 0.1) + 1e-6 * std::sin(37.0 * ph);
    }
  }
};

void run_step(benchmark::State& state, const TwoDof& design) {
  // Limits wide enough not to bite, so the common (unsaturated) path is what is measured.
  const RuntimeCoefficients c = discretize(design, kT_s, {-1e6, 1e6});
  RuntimeController block(c);
  static const Inputs in;
  int i = 0;
  for (auto _ : state) {
    double u = block.step(in.ref[i], in.meas[i]);
    benchmark::DoNotOptimize(u);
    if (++i == Inputs::kCount) i = 0;
  }
  state.counters["order"] = c.n;
}

void BM_Step_PidAlpha3(benchmark::State& s) { run_step(s, pid_alpha(3.0)); }
void BM_Step_PidAlpha3_ITamed1Hz(benchmark::State& s) { run_step(s, pid_alpha(3.0, 2.0 * kPi)); }
void BM_Step_Pi2d(benchmark::State& s) { run_step(s, pi2d()); }
void BM_Step_Ppf(benchmark::State& s) { run_step(s, ppf()); }
void BM_Step_Pvpf(benchmark::State& s) { run_step(s, pvpf()); }
void BM_Step_DampingInjection(benchmark::State& s) { run_step(s, damping_injection()); }

BENCHMARK(BM_Step_PidAlpha3);
BENCHMARK(BM_Step_PidAlpha3_ITamed1Hz);
BENCHMARK(BM_Step_Pi2d);
BENCHMARK(BM_Step_Ppf);
BENCHMARK(BM_Step_Pvpf);
BENCHMARK(BM_Step_DampingInjection);

}  // namespace
}  // namespace nanoloop::controllers

BENCHMARK_MAIN();
