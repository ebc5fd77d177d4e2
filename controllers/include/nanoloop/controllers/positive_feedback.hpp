#pragma once
// PPF and PVPF damping-and-tracking controllers, the comparison of paper 002 (eqs 24-25):
//   u = Ct (r - y) + Cd y,  Ct = kt / s,  Cd = (n1 s + n0)/(s^2 + d1 s + d0).
// PPF feeds back position only (n1 = 0); PVPF feeds back position and velocity.

#include <vector>

#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/transfer_function.hpp"

namespace nanoloop::controllers {

enum class PositiveFeedbackKind { kPpf, kPvpf };

struct PositiveFeedbackSpec {
  PositiveFeedbackKind kind = PositiveFeedbackKind::kPpf;
  std::vector<Mode> modes;  ///< plant for the analysis (first: the design mode)
  double delay_s = 0.0;
  double kt = 0.0;            ///< integral tracking gain of Ct
  double n1 = 0.0, n0 = 0.0;  ///< Cd numerator
  double d1 = 0.0, d0 = 0.0;  ///< Cd denominator
  void validate() const;
};

struct PositiveFeedbackDesign {
  PositiveFeedbackSpec spec;
  TransferFunction Ct;
  TransferFunction Cd;
  TransferFunction plant;
  [[nodiscard]] TwoDof two_dof() const { return TwoDof::tracking_positive_feedback(Ct, Cd); }
};

[[nodiscard]] PositiveFeedbackDesign design_positive_feedback(const PositiveFeedbackSpec& spec);

}  // namespace nanoloop::controllers
