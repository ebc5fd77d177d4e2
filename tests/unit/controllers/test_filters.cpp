// Notch and low-pass sections (filters.hpp): every expected value from the prototypes' closed
// forms, and the series connection checked against the product of responses and against a
// cycle-by-cycle cascade of the two blocks.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "nanoloop/controllers/filters.hpp"
#include "support/expect_rejected.hpp"

namespace nanoloop::controllers {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kT_s = 1.0 / 30000.0;

Complex at_z(const StateSpace& d, double f_hz) { return d.frequency_response(2.0 * kPi * f_hz); }

using test::expect_rejected;

TEST(Filters, NotchCentreAndDepthAreExactInTheDiscreteLoop) {
  // Prewarped at its centre, the discrete notch has the prototype's |N(j w0)| = zeta_z / zeta_p
  // = 10^(-depth/20) at z = e^{j w0 T}; Tustin keeps DC (z = 1 <-> s = 0) and maps s -> inf to
  // z = -1, where the prototype's gain is 1 too.
  const FilterSection n = FilterSection::notch(1578.0, 30.0, 300.0);
  const StateSpace d = discretize(n, kT_s);
  EXPECT_EQ(d.order(), 2);
  EXPECT_NEAR(std::abs(at_z(d, 1578.0)), std::pow(10.0, -30.0 / 20.0), 1e-12);
  EXPECT_NEAR(std::abs(at_z(d, 0.0)), 1.0, 1e-12);
  EXPECT_NEAR(std::abs(d.frequency_response(kPi / kT_s)), 1.0, 1e-9);
  EXPECT_GT(std::abs(at_z(d, 1578.0 * 0.99)), std::abs(at_z(d, 1578.0)));
  EXPECT_GT(std::abs(at_z(d, 1578.0 * 1.01)), std::abs(at_z(d, 1578.0)));
}

TEST(Filters, NotchWidthIsItsMinus3dBBand) {
  // At w' = w (sqrt(1 + zp^2) +- zp):  w'^2 - w^2 = +-2 zp w w', so
  //   |N(jw')|^2 = (zp^2 + zz^2) / (2 zp^2) = (1 + 10^(-depth/10)) / 2,
  // and w+ - w- = 2 zp w: the band is `width` wide, and -3 dB for a deep notch.
  const double f = 1000.0, width = 150.0, depth = 40.0;
  const TransferFunction p = prototype(FilterSection::notch(f, depth, width));
  const double w = 2.0 * kPi * f, zp = width / (2.0 * f);
  const double w_hi = w * (std::sqrt(1.0 + zp * zp) + zp);
  const double w_lo = w * (std::sqrt(1.0 + zp * zp) - zp);
  const double expected = (1.0 + std::pow(10.0, -depth / 10.0)) / 2.0;
  EXPECT_NEAR(std::norm(p.at(w_hi)), expected, 1e-12);
  EXPECT_NEAR(std::norm(p.at(w_lo)), expected, 1e-12);
  EXPECT_NEAR((w_hi - w_lo) / (2.0 * kPi), width, 1e-9);
  EXPECT_NEAR(std::abs(p.at(w)), std::pow(10.0, -depth / 20.0), 1e-12);
}

TEST(Filters, LowPassHasUnitDcGainAndOneOverTwoZetaAtItsCorner) {
  for (const double zeta : {0.3, 0.7071067811865476, 1.5}) {
    const StateSpace d = discretize(FilterSection::low_pass(5000.0, zeta), kT_s);
    EXPECT_NEAR(std::abs(at_z(d, 0.0)), 1.0, 1e-12) << zeta;
    EXPECT_NEAR(std::abs(at_z(d, 5000.0)), 1.0 / (2.0 * zeta), 1e-9) << zeta;
    // Phase -90 deg at the corner, as the prototype's: prewarping keeps the whole value.
    EXPECT_NEAR(std::arg(at_z(d, 5000.0)), -kPi / 2.0, 1e-9) << zeta;
  }
}

// A lead-lag block with two different inputs, so the composition must carry both through.
RuntimeCoefficients sample_controller() {
  const TransferFunction cy(Polynomial::descending({2.0, 2000.0}),
                            Polynomial::descending({1.0, 8000.0}));
  const TransferFunction cr(Polynomial::descending({1.0, 1000.0}),
                            Polynomial::descending({1.0, 8000.0}));
  return discretize(TwoDof{cr, cy}, kT_s);
}

TEST(Filters, WithFiltersIsTheSeriesConnectionInFrequency) {
  const RuntimeCoefficients c = sample_controller();
  const std::vector<FilterSection> fs = {FilterSection::notch(1200.0, 20.0, 200.0),
                                         FilterSection::low_pass(6000.0, 0.5)};
  const RuntimeCoefficients cf = with_filters(c, fs);
  EXPECT_EQ(cf.n, c.n + 4);
  for (const double f_hz : {3.0, 150.0, 1100.0, 1200.0, 4000.0, 14000.0}) {
    const double w = 2.0 * kPi * f_hz;
    const Complex filt = discretize(fs[0], kT_s).frequency_response(w) *
                         discretize(fs[1], kT_s).frequency_response(w);
    for (int in = 0; in < 2; ++in) {
      const Complex want = frequency_response(c, w, in) * filt;
      EXPECT_LT(std::abs(frequency_response(cf, w, in) - want), 1e-9 * std::abs(want))
          << f_hz << " Hz, input " << in;
    }
  }
}

TEST(Filters, WithFiltersStepsLikeTheControllerFollowedByTheFilterCycleByCycle) {
  const RuntimeCoefficients c = sample_controller();
  const FilterSection notch = FilterSection::notch(900.0, 25.0, 120.0);
  RuntimeController composed(with_filters(c, {notch}));
  RuntimeController alone(c);
  const StateSpace f = discretize(notch, kT_s);
  Eigen::Vector2d xf = Eigen::Vector2d::Zero();
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g(0.0, 1.0);
  double worst = 0.0;
  for (int k = 0; k < 3000; ++k) {
    const double r = g(rng), y = g(rng);
    const double uc = alone.step(r, y);
    const double u_cascade = (f.C * xf)(0) + f.D(0, 0) * uc;
    xf = f.A * xf + f.B * uc;
    worst = std::max(worst, std::abs(composed.step(r, y) - u_cascade));
  }
  EXPECT_LT(worst, 1e-9);
}

TEST(Filters, RejectBadSectionsNamingTheField) {
  const double nyq = 15000.0;
  expect_rejected([] { (void)discretize(FilterSection::notch(16000.0, 20.0, 100.0), kT_s); },
                  {"f-hz = 16000", std::to_string(static_cast<int>(nyq))});
  expect_rejected([] { (void)discretize(FilterSection::notch(1000.0, 0.0, 100.0), kT_s); },
                  {"depth-db = 0", "(0, 120]"});
  expect_rejected([] { (void)discretize(FilterSection::notch(1000.0, 20.0, 2000.0), kT_s); },
                  {"width-hz = 2000", "2 f-hz = 2000"});
  expect_rejected([] { (void)discretize(FilterSection::low_pass(1000.0, -1.0), kT_s); },
                  {"zeta = -1", "(0, 10]"});
  expect_rejected([] { (void)discretize(FilterSection::notch(NAN, 20.0, 100.0), kT_s); },
                  {"f-hz = nan"});
}

TEST(Filters, TooManySectionsForTheRuntimeAreRefusedWithTheOrder) {
  // Order 2 + 6 sections x 2 = 14 > 12.
  const RuntimeCoefficients c = sample_controller();
  ASSERT_EQ(c.n, 1);
  std::vector<FilterSection> fs(6, FilterSection::low_pass(5000.0));
  expect_rejected([&] { (void)with_filters(c, fs); }, {"order 13", "kMaxRuntimeOrder = 12"});
  fs.pop_back();
  EXPECT_EQ(with_filters(c, fs).n, 11);
}

// Paper 002's stage, eq (15): four modes sigma2 / (s^2 + a1 s + w2), in m/V as the shipped config.
TransferFunction piezo_plant(std::vector<std::array<double, 3>>& modes) {
  modes = {{51.2, 99.0, 2.025e7},
           {0.05, 7.76, 6.026e7},
           {0.3125, 13.01, 6.61e7},
           {0.6125, 15.86, 9.83e7}};
  TransferFunction g(Polynomial{0.0}, Polynomial{1.0});
  for (const auto& m : modes)
    g = g + TransferFunction(Polynomial{m[0]}, Polynomial::descending({1.0, m[1], m[2]}));
  return g;
}

TEST(Filters, AutoNotchesSitOnThePiezoStagesLightlyDampedModesAboveCrossover) {
  std::vector<std::array<double, 3>> modes;
  const TransferFunction g = piezo_plant(modes);
  auto f_of = [](const std::array<double, 3>& m) { return std::sqrt(m[2]) / (2.0 * kPi); };
  auto zeta_of = [](const std::array<double, 3>& m) { return m[1] / (2.0 * std::sqrt(m[2])); };
  // Mode 1 (716 Hz, zeta 0.011) is the one PI2D is designed on: skipped. Modes 2 (1235 Hz), 3
  // (1294 Hz) and 4 (1578 Hz) are 4.7 % and 22 % apart, more than half the 5 % width: one notch
  // each. All have zeta <= 8e-4: 20 log10(1 / (2 zeta)) > 55 dB, clamped to 40.
  const std::vector<FilterSection> n = auto_notches(g, 300.0, kT_s);
  ASSERT_EQ(n.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    const double f = f_of(modes[i + 1]);
    EXPECT_NEAR(n[i].f_hz, f, 1e-6 * f) << i;
    EXPECT_NEAR(n[i].width_hz, 0.05 * f, 1e-6 * f) << i;
    EXPECT_DOUBLE_EQ(n[i].depth_db, 40.0) << i;
  }
  // Above 1250 Hz only modes 3 and 4 remain.
  EXPECT_EQ(auto_notches(g, 1250.0, kT_s).size(), 2u);
  // Without skipping the first mode, and with wide notches (20 %: modes 2 and 3 within half a
  // width share one, at their mean, widened by their spread).
  AutoNotchOptions wide;
  wide.skip_first_mode = false;
  wide.width_ratio = 0.2;
  const std::vector<FilterSection> all = auto_notches(g, 0.0, kT_s, wide);
  ASSERT_EQ(all.size(), 3u);
  EXPECT_NEAR(all[0].f_hz, f_of(modes[0]), 1e-6 * f_of(modes[0]));
  EXPECT_NEAR(all[0].depth_db, 20.0 * std::log10(1.0 / (2.0 * zeta_of(modes[0]))), 1e-6);
  const double f2 = f_of(modes[1]), f3 = f_of(modes[2]);
  EXPECT_NEAR(all[1].f_hz, 0.5 * (f2 + f3), 1e-6 * f2);
  EXPECT_NEAR(all[1].width_hz, 0.2 * all[1].f_hz + (f3 - f2), 1e-6 * f2);
  EXPECT_NEAR(all[2].f_hz, f_of(modes[3]), 1e-6 * f2);
}

TEST(Filters, AutoNotchesLeaveWellDampedAndLowModesAlone) {
  const TransferFunction damped(Polynomial{1e6},
                                Polynomial::descending({1.0, 2.0 * 0.3 * 6000.0, 3.6e7}));
  AutoNotchOptions all;
  all.skip_first_mode = false;
  EXPECT_TRUE(auto_notches(damped, 0.0, kT_s, all).empty());
  const TransferFunction light(Polynomial{1e6},
                               Polynomial::descending({1.0, 2.0 * 0.01 * 6000.0, 3.6e7}));
  // Its only mode is the one a design rule shapes (the FSM's w0): never notched by default.
  EXPECT_TRUE(auto_notches(light, 0.0, kT_s).empty());
  AutoNotchOptions every;
  every.skip_first_mode = false;
  EXPECT_EQ(auto_notches(light, 0.0, kT_s, every).size(), 1u);
  EXPECT_TRUE(auto_notches(light, 1000.0, kT_s, every).empty());  // 955 Hz: below the crossover
}

}  // namespace
}  // namespace nanoloop::controllers
