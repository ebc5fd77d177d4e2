// The RT promise of the backend: read_inputs and write_outputs never reach the heap. Every plant,
// every optional model (hysteresis, creep, friction, fractional delays), sensor noise and every
// fault kind are active while 100000 cycles run, and both the global operator new/delete and the
// C allocator are counted (Eigen allocates through malloc, not through operator new): the counter
// is nanoloop::alloc_counter, which replaces both. Everything runs on the test's own thread, the
// one a ScopedAllocCount watches; the process-wide count covers any other thread as well.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "nanoloop/daemon/rt/alloc_counter.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

SimConfig everything() {
  FsmSpec fsm;
  fsm.axis.delay_s = 1.23e-4;  // fractional
  fsm.sensor.noise_density = 1e-7;
  PiezoStageSpec piezo;  // tau_fix 2.7 samples at 30 kHz
  piezo.hysteresis.enabled = true;
  piezo.creep.enabled = true;
  piezo.sensor.noise_density = 20e-6;
  RigidLinkSpec link;  // Coulomb + viscous
  link.static_n_m = 2.0 * link.coulomb_n_m;
  link.delay_s = 5.5e-5;
  link.sensor.noise_density = 1e-6;
  link.sensor.adc_bits = 16;
  PointMassSpec mass;
  mass.delay_s = 4.4e-5;
  mass.sensor.noise_density = 1e-6;
  std::vector<FaultSpec> faults = {
      {"stage.x.position", FaultKind::kDropout, 0.1, 0.2, 0.0},
      {"stage.y.position", FaultKind::kStuck, 0.3, 0.5, 1e-6},
      {"fsm.x.angle", FaultKind::kNan, 0.5, 0.7, 0.0},
      {"link.angle", FaultKind::kNoiseBurst, 0.0, 3.0, 1e-3},
      {"mass.position", FaultKind::kSaturation, 1.0, 2.0, 1e-4},
      {"", FaultKind::kSlowCycle, 2.0, 2.5, 1e-5},
      {"stage.x.u", FaultKind::kNoiseBurst, 0.0, 3.0, 0.01},
      {"mass.force", FaultKind::kDropout, 1.5, 1.6, 0.0},
      {"link.torque", FaultKind::kStuck, 2.5, 2.6, 0.02},
      {"fsm.y.current", FaultKind::kSaturation, 0.0, 3.0, 0.1},
  };
  return {3, {{"fsm", fsm}, {"stage", piezo}, {"link", link}, {"mass", mass}}, faults};
}

TEST(Allocation, ReadInputsAndWriteOutputsAllocateNothingOver100000Cycles) {
  SimBackend b(everything(), 1.0 / 30e3);  // design time: allocates freely
  b.open();
  std::vector<Sample> in(b.inputs().size());
  std::vector<double> out(b.outputs().size(), 0.0);
  int slow = 0;
  int not_ok = 0;
  daemon::rt::AllocCounts here{};
  std::uint64_t process = 0;
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount scope;
    for (int k = 0; k < 100000; ++k) {
      const CycleStatus r = b.read_inputs(in);
      slow += r.slow_cycle ? 1 : 0;
      for (const Sample& s : in) not_ok += s.status != SampleStatus::kOk ? 1 : 0;
      const double t = k / 30e3;
      for (std::size_t i = 0; i < out.size(); ++i)
        out[i] = 0.2 * std::sin(2.0 * 3.14159 * (5.0 + static_cast<double>(i)) * t);
      out[4] = 0.02 * std::sin(2.0 * 3.14159 * 2.0 * t);  // link torque: through stick and slip
      const CycleStatus w = b.write_outputs(out);
      not_ok += w.ok() ? 0 : 1;
    }
    here = scope.counts();
    process = daemon::rt::process_allocations() - process_before;
  }
  EXPECT_EQ(here.allocations, 0U);  // operator new and malloc/calloc/realloc/aligned forms
  EXPECT_EQ(process, 0U);
  // The faults were live while counting: 0.5 s of slow cycles at 30 kHz, and bad samples.
  EXPECT_EQ(slow, 15000);
  EXPECT_GT(not_ok, 0);
}

TEST(Allocation, TheCounterSeesAnAllocation) {
  // The instrument works, on both paths the test above closes: operator new (a vector and its
  // buffer) and the C allocator (malloc), each seen by the per-thread and the process-wide count.
  daemon::rt::AllocCounts by_new{};
  daemon::rt::AllocCounts by_malloc{};
  std::uint64_t process_by_new = 0;
  std::uint64_t process_by_malloc = 0;
  std::vector<double>* volatile v = nullptr;  // volatile: the pair may not be elided
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount scope;
    v = new std::vector<double>(100, 1.0);
    by_new = scope.counts();
    process_by_new = daemon::rt::process_allocations() - process_before;
  }
  {
    const std::uint64_t process_before = daemon::rt::process_allocations();
    const daemon::rt::ScopedAllocCount scope;
    void* volatile p = std::malloc(16);  // volatile: the pair may not be elided
    by_malloc = scope.counts();
    process_by_malloc = daemon::rt::process_allocations() - process_before;
    std::free(p);
  }
  EXPECT_GE(by_new.allocations, 2U);
  EXPECT_GE(process_by_new, 2U);
  EXPECT_GE(by_malloc.allocations, 1U);
  EXPECT_GE(by_malloc.bytes, 16U);
  EXPECT_GE(process_by_malloc, 1U);
  delete v;
}

}  // namespace
}  // namespace nanoloop::hal
