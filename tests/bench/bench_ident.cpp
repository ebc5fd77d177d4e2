// Identification maths (controllers/ident): what a design-time run costs.
//  - EstimatePeriodic: 200 lines from 6 periods of 60000 samples (the piezo stage at 30 kHz,
//    2 s periods), u and y transformed by FFTW per period.
//  - FitModal4: the four-mode fit of paper 002 eq (15) to those 200 lines (peak picking,
//    delay scan, variable-projection refinement, Levenberg-Marquardt).
//  - EstimateAndFit: both, the time from a recorded experiment to a model.
//  - FitSecondOrder: the FSM model (paper 000 eq 1) to 150 lines.
//  - DesignMultisine: the 200-line table of 60000 samples with its crest-factor minimization.
//  - the RT side: one next() of each generator.
//  - Identify/<kind>: per excitation kind (multisine, PRBS, chirp, stepped sine), the seconds of
//    excitation its plan plays (counter excitation_s, from the plan: what a run on the daemon
//    takes) and the time of the whole analysis (estimate, fit, validation: analyse_identification)
//    of one offline run on the FSM of the identify tests; w0_err_pct against the configured 200.
//
// Run: bench_ident (the data are simulated once, outside the timed loops).

#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "nanoloop/controllers/ident/excitation.hpp"
#include "nanoloop/controllers/ident/fit.hpp"
#include "nanoloop/controllers/ident/frf.hpp"
#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/excitation_spec.hpp"
#include "nanoloop/daemon/identify.hpp"
#include "nanoloop/daemon/identify_command.hpp"
#include "nanoloop/hal/fsm.hpp"
#include "nanoloop/hal/piezo_stage.hpp"
#include "support/ident_fsm.hpp"

namespace nanoloop::controllers::ident {
namespace {

constexpr double kPi = std::numbers::pi;

MultisineSpec piezo_multisine_spec() {
  MultisineSpec ms;
  ms.sample_rate_hz = 30e3;
  ms.period_samples = 60000;  // 0.5 Hz lines
  ms.f_min_hz = 10.0;
  ms.f_max_hz = 2000.0;
  ms.lines = 100;
  // 25 bins (12.5 Hz) around each mode of eq (15): 100 log-spaced + 100 dense = 200 lines.
  for (const Mode& m : hal::paper_002_eq15_modes()) {
    const int k = static_cast<int>(std::lround(std::sqrt(m.w2) / (2.0 * kPi) * 2.0));
    for (int j = -12; j <= 12; ++j) ms.extra_bins.push_back(k + j);
  }
  // V rms, open loop: mode 1 (23 V/V of sensor voltage at resonance, 115 um/V) must stay well
  // inside the +-10 um stroke the stage clips at.
  ms.amplitude = 0.05;
  return ms;
}

struct PiezoData {
  Multisine m;
  std::vector<double> d, u, y;
  PeriodicOptions opt;
  PiezoData() : m(design_multisine(piezo_multisine_spec())) {
    hal::PiezoStage stage(hal::PiezoStageSpec{}, 1.0 / 30e3);
    std::mt19937_64 rng(1);
    std::normal_distribution<double> noise(0.0, 1e-9);  // 1 nm rms sensor noise
    const long n = 60000L * 6L;
    for (long k = 0; k < n; ++k) {
      const double dk = m.table[static_cast<std::size_t>(k % 60000)];
      y.push_back(stage.position(0) + noise(rng));
      d.push_back(dk);
      u.push_back(dk);
      stage.step({dk, 0.0});
    }
    opt.sample_rate_hz = 30e3;
    opt.period_samples = 60000;
    opt.bins = m.bins;
    opt.transient_periods = 2;
  }
};

const PiezoData& piezo() {
  static const PiezoData data;
  return data;
}

void BM_EstimatePeriodic(benchmark::State& state) {
  const PiezoData& p = piezo();
  for (auto _ : state) benchmark::DoNotOptimize(estimate_periodic(p.d, p.u, p.y, p.opt));
  state.counters["lines"] = static_cast<double>(p.m.bins.size());
}
BENCHMARK(BM_EstimatePeriodic)->Unit(benchmark::kMillisecond);

void BM_FitModal4(benchmark::State& state) {
  const PiezoData& p = piezo();
  const Frf frf = estimate_periodic(p.d, p.u, p.y, p.opt);
  FitResult fit;
  for (auto _ : state) {
    fit = fit_modal(frf, 4);
    benchmark::DoNotOptimize(fit);
  }
  state.counters["lines"] = static_cast<double>(frf.lines.size());
  state.counters["f1_hz"] = fit.mode_estimates[0].f_hz;
  state.counters["rms_db"] = fit.rms_error_db;
  state.counters["fev"] = fit.function_evaluations;
}
BENCHMARK(BM_FitModal4)->Unit(benchmark::kMillisecond);

void BM_EstimateAndFit(benchmark::State& state) {
  const PiezoData& p = piezo();
  for (auto _ : state) {
    const Frf frf = estimate_periodic(p.d, p.u, p.y, p.opt);
    benchmark::DoNotOptimize(fit_modal(frf, 4));
  }
}
BENCHMARK(BM_EstimateAndFit)->Unit(benchmark::kMillisecond);

void BM_FitSecondOrder(benchmark::State& state) {
  // FSM (K = 15, w0 = 200 rad/s, zeta = 0.04, 50 us) open loop at 20 kHz, 150 lines.
  MultisineSpec ms;
  ms.sample_rate_hz = 20e3;
  ms.period_samples = 40000;
  ms.f_min_hz = 2.0;
  ms.f_max_hz = 2000.0;
  ms.lines = 150;
  ms.amplitude = 0.02;
  ms.minimize_crest = false;
  const Multisine m = design_multisine(ms);
  hal::FsmSpec spec;
  spec.axis = SecondOrderPlant{15.0, 200.0, 0.04, 50e-6, 1.0};
  hal::Fsm fsm(spec, 1.0 / 20e3);
  std::mt19937_64 rng(2);
  std::normal_distribution<double> noise(0.0, 1e-6);
  std::vector<double> d, y;
  for (long k = 0; k < 40000L * 6L; ++k) {
    const double dk = m.table[static_cast<std::size_t>(k % 40000)];
    y.push_back(fsm.angle(0) + noise(rng));
    d.push_back(dk);
    fsm.step({dk, 0.0});
  }
  PeriodicOptions o;
  o.sample_rate_hz = 20e3;
  o.period_samples = 40000;
  o.bins = m.bins;
  o.transient_periods = 3;
  const Frf frf = estimate_periodic(d, d, y, o);
  for (auto _ : state) benchmark::DoNotOptimize(fit_second_order(frf));
}
BENCHMARK(BM_FitSecondOrder)->Unit(benchmark::kMillisecond);

void BM_DesignMultisine(benchmark::State& state) {
  const MultisineSpec ms = piezo_multisine_spec();
  double crest = 0.0;
  for (auto _ : state) crest = design_multisine(ms).crest_factor;
  state.counters["crest"] = crest;
}
BENCHMARK(BM_DesignMultisine)->Unit(benchmark::kMillisecond);

void BM_PrbsNext(benchmark::State& state) {
  PrbsGenerator g = design_prbs({16, 1.0, 1});
  for (auto _ : state) benchmark::DoNotOptimize(g.next());
}
BENCHMARK(BM_PrbsNext);

void BM_LogChirpNext(benchmark::State& state) {
  LogChirpGenerator g = design_log_chirp({30e3, 1.0, 2000.0, 1e4, 1.0});
  for (auto _ : state) benchmark::DoNotOptimize(g.next());
}
BENCHMARK(BM_LogChirpNext);

void BM_SteppedSineNext(benchmark::State& state) {
  SteppedSineSpec s;
  s.sample_rate_hz = 30e3;
  s.frequencies_hz = {10.0};
  s.amplitude = 1.0;
  s.measure_cycles = 100000;  // long enough not to finish during the run
  SteppedSineGenerator g = design_stepped_sine(s).generator;
  for (auto _ : state) benchmark::DoNotOptimize(g.next());
}
BENCHMARK(BM_SteppedSineNext);

// The identify tests' FSM (tests/support/ident_fsm.hpp): K = 15, w0 = 200 rad/s, zeta = 0.04, 50
// us, 20 kHz.
const std::string kFsmConfig = nanoloop::daemon::test::ident_fsm_config("fsm-bench");

void BM_Identify(benchmark::State& state, const char* spec) {
  namespace d = nanoloop::daemon;
  const d::Config c = d::load_config_text(kFsmConfig, "fsm-bench.yaml");
  const d::ExcitationPlan plan = d::parse_excitation(spec, c.rate_hz);
  const d::IdentifyRun run = d::run_identification(c, "x", plan, d::ExcitationPoint::kPlantInput);
  d::IdentifyOptions o;
  o.axis = "x";
  d::IdentifyResult r;
  for (auto _ : state) {
    r = d::analyse_identification(plan, run.record, o);
    benchmark::DoNotOptimize(r);
  }
  state.counters["excitation_s"] = plan.duration_s();
  state.counters["lines"] = static_cast<double>(r.plant.lines.size());
  state.counters["w0_err_pct"] = 100.0 * std::abs(r.model.plant_w0 - 200.0) / 200.0;
}
BENCHMARK_CAPTURE(BM_Identify, multisine,
                  "multisine:f-min=5,f-max=2000,lines=60,rms=0.02,periods=3,period-s=0.2")
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Identify, prbs, "prbs:order=10,amplitude=0.03,periods=3,divider=4")
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Identify, chirp, "chirp:f0=5,f1=2000,duration=1,amplitude=0.03")
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(
    BM_Identify, stepped_sine,
    "stepped-sine:f=20;28;32;36;50,amplitude=0.02,settle-cycles=3,measure-cycles=3,blocks=2")
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace nanoloop::controllers::ident

BENCHMARK_MAIN();
