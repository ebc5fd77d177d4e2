// The RT promise of the backend: read_inputs and write_outputs never reach the heap. Every plant,
// every optional model (hysteresis, creep, friction, fractional delays), sensor noise and every
// fault kind are active while 100000 cycles run, and both the global operator new/delete and the
// C allocator are counted (Eigen allocates through malloc, not through operator new).

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>

#include "nanoloop/hal/sim_backend.hpp"

// --- counting allocators ------------------------------------------------------------------------
namespace {
std::atomic<long> g_new_calls{0};
std::atomic<long> g_malloc_calls{0};
std::atomic<bool> g_counting{false};

void* counted_new(std::size_t size) {
  if (g_counting.load(std::memory_order_relaxed))
    g_new_calls.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}

void* counted_new_aligned(std::size_t size, std::align_val_t align) {
  if (g_counting.load(std::memory_order_relaxed))
    g_new_calls.fetch_add(1, std::memory_order_relaxed);
  const auto a = static_cast<std::size_t>(align);
  const std::size_t rounded = (size + a - 1) / a * a;
  if (void* p = std::aligned_alloc(a, rounded == 0 ? a : rounded)) return p;
  throw std::bad_alloc();
}
}  // namespace

void* operator new(std::size_t size) { return counted_new(size); }
void* operator new[](std::size_t size) { return counted_new(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  try {
    return counted_new(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  try {
    return counted_new(size);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t size, std::align_val_t a) { return counted_new_aligned(size, a); }
void* operator new[](std::size_t size, std::align_val_t a) { return counted_new_aligned(size, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

// glibc lets a program replace malloc & co. (glibc manual, "Replacing malloc"); these forward to
// glibc's own implementation and count.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed))
    g_malloc_calls.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) {
  if (g_counting.load(std::memory_order_relaxed))
    g_malloc_calls.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed))
    g_malloc_calls.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
}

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
      {"stage.x.position", FaultKind::dropout, 0.1, 0.2, 0.0},
      {"stage.y.position", FaultKind::stuck, 0.3, 0.5, 1e-6},
      {"fsm.x.angle", FaultKind::nan, 0.5, 0.7, 0.0},
      {"link.angle", FaultKind::noise_burst, 0.0, 3.0, 1e-3},
      {"mass.position", FaultKind::saturation, 1.0, 2.0, 1e-4},
      {"", FaultKind::slow_cycle, 2.0, 2.5, 1e-5},
      {"stage.x.u", FaultKind::noise_burst, 0.0, 3.0, 0.01},
      {"mass.force", FaultKind::dropout, 1.5, 1.6, 0.0},
      {"link.torque", FaultKind::stuck, 2.5, 2.6, 0.02},
      {"fsm.y.current", FaultKind::saturation, 0.0, 3.0, 0.1},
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
  g_new_calls = 0;
  g_malloc_calls = 0;
  g_counting = true;
  for (int k = 0; k < 100000; ++k) {
    const CycleStatus r = b.read_inputs(in);
    slow += r.slow_cycle ? 1 : 0;
    for (const Sample& s : in) not_ok += s.status != SampleStatus::ok ? 1 : 0;
    const double t = k / 30e3;
    for (std::size_t i = 0; i < out.size(); ++i)
      out[i] = 0.2 * std::sin(2.0 * 3.14159 * (5.0 + static_cast<double>(i)) * t);
    out[4] = 0.02 * std::sin(2.0 * 3.14159 * 2.0 * t);  // link torque: through stick and slip
    const CycleStatus w = b.write_outputs(out);
    not_ok += w.ok() ? 0 : 1;
  }
  g_counting = false;
  EXPECT_EQ(g_new_calls.load(), 0);
  EXPECT_EQ(g_malloc_calls.load(), 0);
  // The faults were live while counting: 0.5 s of slow cycles at 30 kHz, and bad samples.
  EXPECT_EQ(slow, 15000);
  EXPECT_GT(not_ok, 0);
}

TEST(Allocation, TheCounterSeesAnAllocation) {
  // The instrument works: a vector growing on the counted path is seen by both counters.
  g_new_calls = 0;
  g_malloc_calls = 0;
  g_counting = true;
  std::vector<double>* v = new std::vector<double>(100, 1.0);
  void* p = std::malloc(16);
  g_counting = false;
  std::free(p);
  EXPECT_GE(g_new_calls.load(), 2);
  EXPECT_GE(g_malloc_calls.load(), 3);
  delete v;
}

}  // namespace
}  // namespace nanoloop::hal
