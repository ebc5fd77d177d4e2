#pragma once
// Excitation signals for identifying a plant from the running loop. Designed once, at design
// time (these functions allocate and throw std::invalid_argument naming the field, the value and
// what is allowed); what the RT thread runs is either a precomputed table (multisine: play
// table[cycle % period_samples]) or a generator object: a plain, trivially copyable struct with
// precomputed coefficients whose next() is noexcept and allocation-free, one call per cycle.
//
// Every signal is defined on the loop's sample grid: sample n is the value injected in cycle n,
// n = 0 the first cycle of the experiment. All frequencies are in Hz, all amplitudes in the unit
// of the channel the signal is added to (A for the FSM's coil, V for the piezo's DAQ output...).
//
// Which to use:
//  - multisine: periodic, chosen lines, low crest factor (Schroeder phases). The default for
//    estimate_periodic(): averaging whole periods gives leakage-free spectra and a noise estimate.
//  - stepped sine: one frequency at a time, each settled, then measured over a whole number of
//    cycles (estimate_stepped_sine()). Best SNR per line, slowest.
//  - log chirp: a sweep, for Welch's H1 (estimate_h1()).
//  - PRBS: maximum-length binary sequence, periodic with period (2^order - 1) * divider, flat
//    spectrum up to ~ 0.4 fs / divider; estimate_periodic() (all bins) or estimate_h1().

#include <array>
#include <cstdint>
#include <vector>

namespace nanoloop::controllers::ident {

// --- multisine -------------------------------------------------------------------------------

enum class AmplitudeKind {
  kPeak,  ///< amplitude = max |table[n]|
  kRms,   ///< amplitude = rms of the table (over one period)
};

enum class MultisinePhase {
  kSchroeder,  ///< low crest factor, deterministic (see design_multisine)
  kRandom,     ///< independent uniform phases from `seed` (std::mt19937_64)
  kZero,       ///< all cosines in phase: the worst crest factor, sqrt(2 lines); for reference
};

struct MultisineSpec {
  double sample_rate_hz = 0.0;  ///< the loop rate
  int period_samples = 0;       ///< N: one period of the table; the line spacing is fs / N
  double f_min_hz = 0.0;        ///< lines log-spaced from f_min to f_max, snapped to bins k fs/N
  double f_max_hz = 0.0;
  int lines = 0;  ///< how many log-spaced lines (0 allowed when extra_bins is set)
  /// More bins k (1 <= k < N/2), merged with the log-spaced ones (duplicates counted once): e.g.
  /// a dense band around a resonance a first coarse run found.
  std::vector<int> extra_bins;
  double amplitude = 0.0;  ///< > 0, of the whole signal, see amplitude_kind
  AmplitudeKind amplitude_kind = AmplitudeKind::kRms;
  MultisinePhase phase = MultisinePhase::kSchroeder;
  /// kSchroeder only: then lower the crest factor further by moving the phases (design_multisine).
  bool minimize_crest = true;
  std::uint64_t seed = 1;  ///< for MultisinePhase::kRandom

  void validate() const;  ///< throws std::invalid_argument naming the field
};

/// One period of  d[n] = a sum_i cos(2 pi k_i n / N + phi_i),  n = 0 .. N-1: equal amplitude a on
/// every excited bin k_i, nothing elsewhere (the table is built by an inverse FFT, so its DFT is
/// a N/2 e^{j phi_i} on the lines and zero, to rounding, on every other bin).
struct Multisine {
  std::vector<double> table;       ///< N samples: inject table[n % N] in cycle n
  std::vector<int> bins;           ///< excited DFT bins k_i, ascending, distinct, 1 <= k < N/2
  std::vector<double> freqs_hz;    ///< k_i fs / N
  std::vector<double> phases_rad;  ///< phi_i
  int period_samples = 0;
  double sample_rate_hz = 0.0;
  double line_amplitude = 0.0;  ///< a
  double peak = 0.0;            ///< max |table|
  double rms = 0.0;
  double crest_factor = 0.0;  ///< peak / rms

  [[nodiscard]] double period_s() const noexcept { return period_samples / sample_rate_hz; }
};

/// Lines: f_j = f_min (f_max/f_min)^(j/(lines-1)), each snapped to the nearest bin inside
/// [ceil(f_min N/fs), floor(f_max N/fs)] and within 1 .. N/2-1; where the log spacing is finer
/// than fs/N, colliding lines move to the next free bin (the low end becomes linearly spaced).
/// Throws if the lines do not fit in the available bins.
///
/// Schroeder phases, generalized to arbitrary bins (Schroeder 1970, IEEE Trans. Inf. Theory 16,
/// 85-89, for harmonics k = 1..L with power shares p_l: phi_k = -2 pi sum_{l<k} (k - l) p_l). The
/// formula spreads the lines in time like a sweep: line l's energy arrives at time
/// T sum_{m<=l} p_m, i.e. a group delay -d phi / d omega proportional to the power below it. For
/// bins k_i that are not consecutive the same construction gives
///     phi_i = -2 pi sum_{l<i} (k_i - k_l) p_l,   p_l = 1/L (equal amplitudes),
/// which reduces to Schroeder's formula for consecutive harmonics (crest factor ~1.7 for 50 or
/// 100 of them; zero phase: sqrt(2 L) = 10 for 50). For sparse log-spaced lines the sweep picture
/// fails (a line's dwell time T/L is shorter than the inverse of its distance to the next line)
/// and Schroeder's phases give 3-4.5, no better than random ones. Hence minimize_crest: starting
/// from Schroeder's phases, conjugate-gradient descent (Polak-Ribiere) on ||x||_p / ||x||_2 over
/// the phases for p = 4, 8, ..., 128 (the Lp approach to the Chebyshev problem, Guillaume,
/// Schoukens, Pintelon & Kollar 1991, IEEE Trans. Instrum. Meas. 40(6), 982-989), the gradient
/// by one FFT per step (~1000 FFTs of the period; 0.5 s for N = 20000). The best table seen is
/// kept, so the crest factor never exceeds Schroeder's. 50 log-spaced lines 5 Hz..2 kHz on
/// 5 Hz bins: 1.8 (Schroeder 3.0); 50 lines 2 Hz..2 kHz on 1 Hz bins: 2.3 (Schroeder 4.4).
/// The lines, amplitudes and exact spectrum are the same either way; only the phases differ.
[[nodiscard]] Multisine design_multisine(const MultisineSpec& spec);

// --- stepped sine ----------------------------------------------------------------------------

/// Most frequencies a stepped-sine generator holds (its schedule is a fixed-size array, so the
/// generator is a plain struct the RT side can copy into place).
inline constexpr int kMaxSteppedSineSteps = 256;

struct SteppedSineSpec {
  double sample_rate_hz = 0.0;
  std::vector<double> frequencies_hz;  ///< each 0 < f < fs/2; played in this order
  double amplitude = 0.0;              ///< peak of the sine, > 0
  int settle_cycles = 10;              ///< cycles of the sine before measuring, >= 0
  int measure_cycles = 10;             ///< cycles in one measured block, >= 1
  int blocks = 4;                      ///< measured blocks per frequency, >= 1 (>= 2 for a std)

  void validate() const;
};

/// One frequency of the schedule. Samples [start, start + settle_samples) settle,
/// [measure_start, measure_start + blocks * block_samples) are measured; each block holds
/// exactly measure_cycles cycles: f_hz = measure_cycles * fs / block_samples (the requested
/// frequency snapped so that a block is a whole number of samples and of cycles).
struct SteppedSineStep {
  double f_hz = 0.0;
  double requested_hz = 0.0;
  long start = 0;
  long settle_samples = 0;
  long measure_start = 0;
  long block_samples = 0;
  int cycles_per_block = 0;
  int blocks = 0;
  [[nodiscard]] long end() const noexcept { return measure_start + blocks * block_samples; }
};

/// d[n] = amplitude sin(2 pi f_j (n - start_j) / fs) during step j (the phase restarts at 0 at
/// each step's first sample), 0 after the last step. next() runs a rotating phasor (two
/// multiply-adds and a renormalization per sample), restarted exactly at each step.
struct SteppedSineGenerator {
  struct Step {
    long length = 0;                  ///< settle + blocks * block samples
    double cos_w = 1.0, sin_w = 0.0;  ///< e^{j 2 pi f / fs}
  };
  std::array<Step, kMaxSteppedSineSteps> steps{};
  int step_count = 0;
  double amplitude = 0.0;
  // running state
  int step = 0;
  long n = 0;  ///< sample within the step
  double c = 1.0, s = 0.0;

  /// The next sample (cycle 0 first).
  double next() noexcept {
    if (step >= step_count) return 0.0;
    const double out = amplitude * s;
    const Step& st = steps[static_cast<std::size_t>(step)];
    if (++n >= st.length) {
      ++step;
      n = 0;
      c = 1.0;
      s = 0.0;
    } else {
      const double c1 = c * st.cos_w - s * st.sin_w;
      const double s1 = s * st.cos_w + c * st.sin_w;
      const double g = 0.5 * (3.0 - (c1 * c1 + s1 * s1));  // keeps |phasor| = 1 (Newton step)
      c = c1 * g;
      s = s1 * g;
    }
    return out;
  }
  [[nodiscard]] bool done() const noexcept { return step >= step_count; }
  void reset() noexcept {
    step = 0;
    n = 0;
    c = 1.0;
    s = 0.0;
  }
};

struct SteppedSine {
  std::vector<SteppedSineStep> steps;
  double sample_rate_hz = 0.0;
  double amplitude = 0.0;
  long total_samples = 0;          ///< end of the last step
  SteppedSineGenerator generator;  ///< at rest (sample 0 next)
};

[[nodiscard]] SteppedSine design_stepped_sine(const SteppedSineSpec& spec);

// --- log chirp -------------------------------------------------------------------------------

struct LogChirpSpec {
  double sample_rate_hz = 0.0;
  double f0_hz = 0.0;       ///< start frequency, > 0
  double f1_hz = 0.0;       ///< end frequency, > 0, != f0, < fs/2
  double duration_s = 0.0;  ///< > 0, at least 2 samples
  double amplitude = 0.0;   ///< peak, > 0

  void validate() const;
};

/// Exponential sweep: instantaneous frequency f(t) = f0 (f1/f0)^(t/D), phase
///   phi(t) = 2 pi f0 D / ln(f1/f0) ((f1/f0)^(t/D) - 1),   d[n] = amplitude sin(phi(n / fs)),
/// for n < samples, then 0. next() keeps g = (f1/f0)^(n / (fs D)) by one multiplication per
/// sample (relative error ~ n eps, 1e-10 after 1e6 samples) and calls std::sin.
struct LogChirpGenerator {
  double amplitude = 0.0;
  double phase_scale = 0.0;  ///< 2 pi f0 D / ln(f1/f0)
  double ratio = 1.0;        ///< (f1/f0)^(1/(fs D)): g's factor per sample
  long samples = 0;          ///< round(D fs)
  // running state
  long n = 0;
  double g = 1.0;

  double next() noexcept;
  [[nodiscard]] bool done() const noexcept { return n >= samples; }
  void reset() noexcept {
    n = 0;
    g = 1.0;
  }
  /// f(t) at sample n [Hz]: f0 g(n), for checks and plots.
  [[nodiscard]] double frequency_hz(long sample, double sample_rate_hz) const noexcept;
};

[[nodiscard]] LogChirpGenerator design_log_chirp(const LogChirpSpec& spec);

// --- PRBS ------------------------------------------------------------------------------------

inline constexpr int kMinPrbsOrder = 2;
/// Longest register: the period at order 24 is 16.7 M bits (9 minutes at 30 kHz); every order's
/// taps are checked for the full period 2^n - 1 by the unit tests.
inline constexpr int kMaxPrbsOrder = 24;

struct PrbsSpec {
  int order = 10;          ///< n, kMinPrbsOrder .. kMaxPrbsOrder: period 2^n - 1 bits
  double amplitude = 0.0;  ///< d = +amplitude or -amplitude, > 0
  int divider = 1;         ///< samples per bit, >= 1 (the bit rate is fs / divider)

  void validate() const;
};

/// Fibonacci LFSR with the taps of a primitive polynomial (maximum length): the bit sequence
/// repeats every 2^n - 1 bits and has 2^(n-1) ones. Each bit is held for `divider` samples; a one
/// is +amplitude. Period in samples: (2^n - 1) * divider. Starts from the all-ones state.
struct PrbsGenerator {
  std::uint32_t mask = 0;  ///< taps
  int order = 0;
  int divider = 1;
  double amplitude = 0.0;
  // running state
  std::uint32_t state = 0;
  int count = 0;  ///< samples the current bit has been held

  double next() noexcept;
  void reset() noexcept;
  [[nodiscard]] long period_samples() const noexcept {
    return ((1L << order) - 1L) * static_cast<long>(divider);
  }
};

[[nodiscard]] PrbsGenerator design_prbs(const PrbsSpec& spec);

}  // namespace nanoloop::controllers::ident
