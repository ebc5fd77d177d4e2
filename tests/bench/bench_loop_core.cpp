// Execution time of one loop cycle, LoopCore::step(), for 1, 2 and 8 axes: what the RT thread of
// nanoloopd does per period apart from waiting (issue 4, "Measured, in tests/bench/"). step() is
//   backend.read_inputs() -> per axis: safety checks, reference, controller ->
//   backend.write_outputs()
// and here the backend is the simulator, so its read and write include integrating the plants.
//
// Configurations (built as YAML text in code, loaded with load_config_text like a config file):
//   Fsm/1   one `fsm` plant (a two-axis mirror), axis x only          (the y axis is simulated
//                                                                      too, left open-loop at 0)
//   Fsm/2   one `fsm` plant, axes x and y                             (config/fsm-pid-alpha.yaml)
//   Fsm/8   four `fsm` plants fsm0..fsm3, axes fsmN_x / fsmN_y on fsmN.{x,y}.{angle,current}
//   Piezo/2 config/piezo-pi2d.yaml as shipped: piezo_xy plant, 2DOF-PI2D on x and y (30 kHz)
// Controllers and plants as in config/fsm-pid-alpha.yaml (PID-alpha, alpha 3, 400 Hz, I tamed
// below 1 Hz, 100 us plant dead time, 16-bit sensor, no noise). All axes start RUNNING
// (LoopCore::Options{.start_running = true}) and track a 100 Hz sine, so the controllers and
// plants do real work (a loop at rest on all-zero states would be a best case).
//
// Each configuration is measured twice:
//   BM_Step/...        LoopCore::step(): the cycle   -> counters ns_per_cycle, ns_per_axis and
//                      budget_pct (ns_per_cycle as % of the loop period: 20 us at 50 kHz)
//   BM_BackendOnly/... the sim backend's read_inputs() + write_outputs() alone (same outputs
//                      every cycle), so step - backend ~ what LoopCore itself costs.
//
// Run: bench_loop_core [--benchmark_repetitions=5 --benchmark_report_aggregates_only=true]
// On a busy machine, as the RT thread runs (pinned, SCHED_FIFO, so other work does not preempt
// it; the CPU-time counters also leave out RT-throttling freezes):
//   chrt -f 80 taskset -c 1 bench_loop_core
// The machine (CPU model, kernel) is added to Google Benchmark's context block.

#include <benchmark/benchmark.h>
#include <sys/utsname.h>
#include <time.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/daemon/config.hpp"
#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/trajectory.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::daemon {
namespace {

// --- configurations ------------------------------------------------------------------------

// The axis block of config/fsm-pid-alpha.yaml, with its channels.
std::string fsm_axis(const std::string& name, const std::string& plant, const std::string& xy) {
  return "  - name: " + name + "\n" + "    sensor: " + plant + "." + xy + ".angle\n" +
         "    actuator: " + plant + "." + xy + ".current\n" +
         "    controller:\n"
         "      method: pid-alpha\n"
         "      plant-gain: 12.45\n"
         "      plant-w0: 130.1\n"
         "      plant-zeta: 0.06\n"
         "      delay: 1.0e-4\n"
         "      fc-hz: 400\n"
         "      alpha: 3\n"
         "      i-taming-hz: 1\n"
         "    limits:\n"
         "      reference: [-0.0262, 0.0262]\n"
         "      slew: 100\n"
         "      output: [-2.0, 2.0]\n"
         "      following-error: 0.005\n"
         "      saturation-time: 0.01\n"
         "      stale-cycles: 5\n"
         "    safe-output: 0.0\n";
}

std::string fsm_plant(const std::string& name) {
  return "      - kind: fsm\n"
         "        name: " +
         name + "\n" +
         "        delay-s: 1.0e-4\n"
         "        sensor:\n"
         "          adc-bits: 16\n"
         "          noise-density: 0\n";
}

// n_axes 1 or 2: one plant "fsm", axes x (and y). 8: plants fsm0..fsm3, two axes each.
std::string fsm_config_text(int n_axes) {
  std::string plants;
  std::string axes;
  if (n_axes <= 2) {
    plants = fsm_plant("fsm");
    axes = fsm_axis("x", "fsm", "x");
    if (n_axes == 2) axes += fsm_axis("y", "fsm", "y");
  } else {
    for (int p = 0; p < n_axes / 2; ++p) {
      const std::string pn = "fsm" + std::to_string(p);
      plants += fsm_plant(pn);
      axes += fsm_axis(pn + "_x", pn, "x") + fsm_axis(pn + "_y", pn, "y");
    }
  }
  return "name: bench-fsm\n"
         "loop:\n"
         "  rate-hz: 50000\n"
         "backend:\n"
         "  type: sim\n"
         "  options:\n"
         "    seed: 1\n"
         "    plants:\n" +
         plants + "axes:\n" + axes;
}

std::string read_text(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error("cannot read " + path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// --- the loop under test -------------------------------------------------------------------

struct Rig {
  Config config;
  std::unique_ptr<hal::Backend> backend;
  std::unique_ptr<LoopCore> core;

  Rig(const std::string& text, const std::string& name, double sine_amplitude) {
    config = load_config_text(text, name);
    backend = hal::BackendRegistry::with_builtin_backends().create(
        config.backend_type, config.backend_options, {config.period_s()});
    backend->open();
    core = std::make_unique<LoopCore>(loop_setup(config), *backend,
                                      LoopCore::Options{.start_running = true});
    for (std::size_t i = 0; i < core->axis_count(); ++i) {
      Command c;
      c.kind = Command::Kind::kTrajectory;
      c.axis = static_cast<std::uint8_t>(i);
      c.trajectory = Trajectory::sine(sine_amplitude, 100.0);
      core->apply(c);
    }
    // Past the start transient (the 100 us dead time, the first sine period).
    for (int k = 0; k < 1000; ++k) core->step();
  }

  // An axis that left RUNNING (a trip) would make the figure meaningless: report it.
  [[nodiscard]] std::string fault() const {
    for (std::size_t i = 0; i < core->axis_count(); ++i)
      if (core->state(i) != AxisState::kRunning)
        return "axis " + core->axis_name(i) + " is " + std::string(to_string(core->state(i))) +
               " (" + std::string(to_string(core->fault_cause(i))) + ")";
    return {};
  }
};

// CPU time of this thread in ns: unaffected by preemption or an RT-throttling freeze.
std::int64_t thread_cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return std::int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

// ns_per_cycle / ns_per_axis: this thread's CPU time over the timed loop's iterations (about the
// CPU column; Google Benchmark's inverted rate counters would print them as "seconds").
void counters(benchmark::State& state, std::size_t axes, double rate_hz, std::int64_t cpu_ns) {
  const double ns = static_cast<double>(cpu_ns);
  const double it = static_cast<double>(state.iterations());
  state.counters["axes"] = static_cast<double>(axes);
  state.counters["rate_hz"] = rate_hz;
  state.counters["ns_per_cycle"] = ns / it;
  state.counters["ns_per_axis"] = ns / it / static_cast<double>(axes);
  state.counters["budget_pct"] = 100.0 * ns / it * rate_hz * 1e-9;  // of the loop period
}

void run_step(benchmark::State& state, Rig& rig) {
  const std::int64_t t0 = thread_cpu_ns();
  for (auto _ : state) {
    rig.core->step();
    benchmark::ClobberMemory();
  }
  const std::int64_t elapsed = thread_cpu_ns() - t0;
  if (const std::string f = rig.fault(); !f.empty()) state.SkipWithError(f.c_str());
  counters(state, rig.core->axis_count(), rig.config.rate_hz, elapsed);
}

void run_backend(benchmark::State& state, Rig& rig) {
  std::vector<hal::Sample> in(rig.backend->inputs().size());
  std::vector<double> out(rig.backend->outputs().size(), 0.0);
  // Hold the outputs the loop last wrote, so the plants stay where the loop left them.
  for (std::size_t i = 0; i < rig.core->axis_count(); ++i) {
    const AxisConfig& a = rig.config.axes[i];
    const auto k = hal::find_channel(rig.backend->outputs(), a.actuator);
    if (k) out[*k] = rig.core->last().axes[i].sample.output;
  }
  const std::int64_t t0 = thread_cpu_ns();
  for (auto _ : state) {
    const hal::CycleStatus r = rig.backend->read_inputs(in);
    const hal::CycleStatus w = rig.backend->write_outputs(out);
    benchmark::DoNotOptimize(r);
    benchmark::DoNotOptimize(w);
    benchmark::ClobberMemory();
  }
  counters(state, rig.core->axis_count(), rig.config.rate_hz, thread_cpu_ns() - t0);
}

Rig& fsm_rig(int axes) {
  // One rig per configuration, built once (outside the timed region).
  static std::unique_ptr<Rig> rigs[9];
  if (!rigs[axes])
    rigs[axes] = std::make_unique<Rig>(fsm_config_text(axes),
                                       "bench-fsm-" + std::to_string(axes) + ".yaml", 1e-4);
  return *rigs[axes];
}

Rig& piezo_rig() {
  static std::unique_ptr<Rig> rig;
  if (!rig)
    rig = std::make_unique<Rig>(read_text(std::string(NANOLOOP_CONFIG_DIR) + "/piezo-pi2d.yaml"),
                                "piezo-pi2d.yaml", 1e-6);
  return *rig;
}

void BM_Step_Fsm(benchmark::State& s) { run_step(s, fsm_rig(static_cast<int>(s.range(0)))); }
void BM_BackendOnly_Fsm(benchmark::State& s) {
  run_backend(s, fsm_rig(static_cast<int>(s.range(0))));
}
void BM_Step_PiezoPi2d(benchmark::State& s) { run_step(s, piezo_rig()); }
void BM_BackendOnly_PiezoPi2d(benchmark::State& s) { run_backend(s, piezo_rig()); }

BENCHMARK(BM_Step_Fsm)->ArgName("axes")->Arg(1)->Arg(2)->Arg(8);
BENCHMARK(BM_BackendOnly_Fsm)->ArgName("axes")->Arg(1)->Arg(2)->Arg(8);
BENCHMARK(BM_Step_PiezoPi2d);
BENCHMARK(BM_BackendOnly_PiezoPi2d);

std::string machine() {
  std::string model = "?";
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);) {
    if (line.rfind("model name", 0) == 0) {
      model = line.substr(line.find(':') + 2);
      break;
    }
  }
  utsname u{};
  uname(&u);
  const std::string v = u.version;
  const bool rt =
      v.find("PREEMPT_RT") != std::string::npos || v.find("PREEMPT RT") != std::string::npos;
  return model + ", " + std::to_string(benchmark::CPUInfo::Get().num_cpus) + " CPUs, Linux " +
         u.release + (rt ? " (PREEMPT_RT)" : " (not PREEMPT_RT)");
}

}  // namespace
}  // namespace nanoloop::daemon

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::AddCustomContext("machine", nanoloop::daemon::machine());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
