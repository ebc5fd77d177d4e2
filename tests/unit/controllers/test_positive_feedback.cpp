// PPF / PVPF of paper 002 eqs (24)-(25) as two-degree-of-freedom controllers.
#include <gtest/gtest.h>

#include "nanoloop/controllers/positive_feedback.hpp"

namespace nanoloop::controllers {
namespace {

PositiveFeedbackSpec pvpf() {
  PositiveFeedbackSpec s;
  s.kind = PositiveFeedbackKind::kPvpf;
  s.modes = {{1.024e7, 99, 2.025e7}};
  s.kt = 1771;
  s.n1 = -9450;
  s.n0 = 7.123e7;
  s.d1 = 1.298e4;
  s.d0 = 9.687e7;
  return s;
}

TEST(PositiveFeedback, TwoDofFormIsTrackingPlusPositiveFeedback) {
  // u = Ct (r - y) + Cd y = Ct r - (Ct - Cd) y.
  const PositiveFeedbackDesign d = design_positive_feedback(pvpf());
  const TwoDof c = d.two_dof();
  for (double w : {10.0, 1e3, 5e3, 1e5}) {
    const Complex s(0, w);
    EXPECT_LT(std::abs(c.cr(s) - 1771.0 / s), 1e-9 * std::abs(c.cr(s)));
    const Complex cd = (-9450.0 * s + 7.123e7) / (s * s + 1.298e4 * s + 9.687e7);
    EXPECT_LT(std::abs(c.cy(s) - (1771.0 / s - cd)), 1e-9 * std::abs(c.cy(s)));
  }
}

TEST(PositiveFeedback, PpfRefusesAVelocityTerm) {
  PositiveFeedbackSpec s = pvpf();
  s.kind = PositiveFeedbackKind::kPpf;
  try {
    (void)design_positive_feedback(s);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("ppf: cd-n1 = -9450"), std::string::npos) << e.what();
  }
  s = pvpf();
  s.d0 = -1;
  EXPECT_THROW((void)design_positive_feedback(s), std::invalid_argument);
}

}  // namespace
}  // namespace nanoloop::controllers
