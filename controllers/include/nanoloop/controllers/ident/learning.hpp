#pragma once
// Iterative learning control for a periodic trajectory (a scan repeated many times): a
// feedforward table of one period, added to the controller's output, improved after each period
// from the error it left. Design time only (allocates, throws std::invalid_argument naming the
// field); what the loop plays is the table (a plain array of one period, swapped at a period
// boundary by the caller).
//
// Signals of one period, N samples at the loop's period T. With the feedforward u added to the
// controller's output, the error of a trial is  e = e0 - G u,  G = P S = P / (1 + P Cy) the
// process sensitivity (u -> y with the loop closed) and e0 what feedback alone leaves. The law
//     u_{j+1} = Q (u_j + L e_j)
// gives, where Q = 1,  e_{j+1} = (1 - G L) e_j.  On the DFT bins of one period (the trajectory
// and, in steady state, every signal of the loop are N-periodic, so circular convolution is
// exact):
//   L(k) = alpha / G_model(e^{j w_k T}), w_k = 2 pi k / (N T): the model's inverse, applied over
//          the whole period at once, so the delay's phase is undone by using the error's future
//          samples from the last trial (the preview a causal filter does not have);
//   Q(k) = 1 up to 0.8 f_c, a raised-cosine roll-off to 0 at f_c, 0 above: real, hence zero phase;
//          what lies above f_c (where the model is not trusted) is never learned; nor is DC
//          when G(0) is zero or undefined (integral action: the loop leaves no mean error).
// Convergence: the table converges, and the error's 2-norm decreases monotonically in the
// iteration (Parseval over the period), when
//     rho = max_k |Q(k)| |1 - L(k) G_true(k)| < 1,
// i.e. |1 - alpha G_true / G_model| < 1 on every learned line: the model's phase error below
// 90 deg (and, with no phase error, its gain error below a factor 2/alpha). check_convergence()
// evaluates rho against a second response (the simulator's plant, a measured FRF) before learning
// starts. Without Q the lines above f_c would be learned with a wrong model and diverge.
//
// Reference: Bristow, Tharayil & Alleyne, "A survey of iterative learning control", IEEE Control
// Systems Magazine 26(3), 96-114, 2006 (the Q-filtered law and its frequency-domain condition).

#include <complex>
#include <functional>
#include <span>
#include <vector>

namespace nanoloop::controllers::ident {

struct LearningSpec {
  int period_samples = 0;  ///< N: one period of the trajectory, 4 .. 2^22
  double dt_s = 0.0;       ///< the loop period
  double cutoff_hz = 0.0;  ///< f_c of Q, 0 < f_c <= fs/2
  double gain = 1.0;       ///< alpha, 0 < alpha <= 1

  void validate() const;
};

/// The response of G at w [rad/s] (e.g. SampledLoop's P(w) * S(w)).
using Response = std::function<std::complex<double>(double w_rad_s)>;

struct LearningLaw {
  LearningSpec spec;
  std::vector<double> q;                ///< Q(k), k = 0 .. N/2
  std::vector<std::complex<double>> l;  ///< L(k), 0 where Q(k) = 0
  [[nodiscard]] double bin_hz(std::size_t k) const noexcept {
    return static_cast<double>(k) / (spec.period_samples * spec.dt_s);
  }
};

/// Q and L from the model's G. Throws if the model is zero or not finite on a learned line.
[[nodiscard]] LearningLaw design_learning(const LearningSpec& spec, const Response& g_model);

struct Convergence {
  double rho = 0.0;       ///< max_k |Q(k)| |1 - L(k) G(k)|
  double worst_hz = 0.0;  ///< where it is reached
  [[nodiscard]] bool monotonic() const noexcept { return rho < 1.0; }
};
/// rho against `g` (the model itself gives 1 - alpha on the flat part of Q).
[[nodiscard]] Convergence check_convergence(const LearningLaw& law, const Response& g);

/// One iteration: Q (u + L e) over one period. u and e hold N samples each (u may be empty for
/// the first trial: zeros).
[[nodiscard]] std::vector<double> learn(const LearningLaw& law, std::span<const double> u,
                                        std::span<const double> e);

/// The error of one measured period, and the table that played it.
struct TrialStats {
  int iteration = 0;       ///< 0: before learning (feedback alone, or a table given to start from)
  double rms_error = 0.0;  ///< over the measured period
  double max_error = 0.0;
  double feedforward_peak = 0.0;  ///< max |table| of the table that played
  std::size_t clipped = 0;        ///< samples of that table clipped to the output limits
};

/// How a LearningRun ended (kRunning: it has not).
enum class LearningEnd { kRunning, kIterationsDone, kConverged, kRose, kTripped, kStopped };

/// kUntilConverged: learn, and stop when the error stops falling (below). kContinuous: keep
/// applying the law for all `iterations` (repetitive control: the table follows a plant that
/// drifts); every trial's table is taken whatever its error, none is undone.
enum class LearningMode { kUntilConverged, kContinuous };

/// The law driven over trials, one for every caller (`nanoloop simulate --learn`, nanoloopd's
/// learner): which table the next trial plays, which table is kept, when learning stops. A
/// trial plays trial() from a period boundary and its caller measures one whole period of the
/// error (after letting the loop settle); observe() takes that error. Then:
///   trial 0 plays `start` (empty: no table, feedback alone); every later trial j plays
///   u_j = clip(Q (u_{j-1} + L e_{j-1})) to [out_min, out_max] (the samples clipped counted);
///   learning stops after `iterations` updates (kIterationsDone), when an iteration lowers the
///   RMS error by less than 1 % (kConverged, that table kept), when one raises it (kRose: its
///   table undone, the previous one kept), or at trip() (kTripped: frozen, the last kept table
///   stays the result) or stop() (kStopped).
/// LearningMode::kContinuous never stops on the error: it runs all `iterations` updates (or to
/// trip() or stop()), each one from the last trial's table and error, and kept() is the last
/// table observed (the one the loop plays on). Whether the error then stays where it converged
/// is the law's monotonicity (rho < 1): daemon_test_feedforward_learning checks it over 1000
/// periods on the simulated piezo stage.
class LearningRun {
 public:
  LearningRun(LearningLaw law, int iterations, double out_min, double out_max,
              std::vector<double> start = {}, LearningMode mode = LearningMode::kUntilConverged);

  /// The table of the next trial (empty: none, trial 0 without a start table).
  [[nodiscard]] const std::vector<double>& trial() const noexcept { return trial_; }
  [[nodiscard]] int trial_iteration() const noexcept { return static_cast<int>(history_.size()); }
  [[nodiscard]] std::size_t trial_clipped() const noexcept { return trial_clipped_; }
  /// The error of the trial's measured period (N samples). False once learning has ended.
  bool observe(std::span<const double> e);
  void trip() noexcept;
  void stop() noexcept;

  [[nodiscard]] bool running() const noexcept { return end_ == LearningEnd::kRunning; }
  [[nodiscard]] LearningEnd end() const noexcept { return end_; }
  [[nodiscard]] const std::vector<TrialStats>& history() const noexcept { return history_; }
  [[nodiscard]] std::size_t kept_iteration() const noexcept { return best_; }
  [[nodiscard]] const std::vector<double>& kept() const noexcept { return kept_; }
  /// The error of trial 0 and of the kept table's trial (empty before trial 0 is observed).
  [[nodiscard]] const std::vector<double>& error_start() const noexcept { return e_start_; }
  [[nodiscard]] const std::vector<double>& error_kept() const noexcept { return e_kept_; }
  /// The iteration whose trial ended learning (the one that rose, tripped or stopped).
  [[nodiscard]] int end_iteration() const noexcept { return end_iteration_; }
  [[nodiscard]] const LearningLaw& law() const noexcept { return law_; }
  [[nodiscard]] int iterations() const noexcept { return iterations_; }
  [[nodiscard]] LearningMode mode() const noexcept { return mode_; }

 private:
  void propose();

  LearningLaw law_;
  int iterations_;
  double out_min_, out_max_;
  std::vector<double> trial_, kept_, e_start_, e_kept_;
  std::size_t trial_clipped_ = 0;
  std::vector<TrialStats> history_;
  std::size_t best_ = 0;
  double last_rms_ = 0.0;
  LearningEnd end_ = LearningEnd::kRunning;
  int end_iteration_ = 0;
  LearningMode mode_ = LearningMode::kUntilConverged;
};

}  // namespace nanoloop::controllers::ident
