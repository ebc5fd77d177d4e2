// The capacitive sensor of paper 002 section 4 (+-50 um <-> +-10 V) read by a 16-bit +-10 V
// converter: quantisation step, rails, noise level from the density, reproducibility.

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <vector>

#include "nanoloop/hal/sensor.hpp"
#include "nanoloop/hal/sim_backend.hpp"

namespace nanoloop::hal {
namespace {

TEST(Sensor, CapacitiveSensorScalingIsTenVoltsPerFiftyMicrometres) {
  const SensorSpec s = SensorSpec::capacitive();
  EXPECT_DOUBLE_EQ(s.raw_per_si, 2e5);
  EXPECT_DOUBLE_EQ(s.scaling().to_si(10.0), 50e-6);
  EXPECT_DOUBLE_EQ(s.scaling().to_si(-10.0), -50e-6);
  EXPECT_DOUBLE_EQ(s.si_range().max, 50e-6);
  // 16 bits over 20 V: LSB = 20 / 65536 V = 305.2 uV = 1.526 nm.
  EXPECT_DOUBLE_EQ(s.lsb_raw(), 20.0 / 65536.0);
  EXPECT_DOUBLE_EQ(s.lsb_raw() * s.scaling().si_per_raw, 20.0 / 65536.0 * 5e-6);
}

TEST(Sensor, QuantisationStepIsOneLsbAndErrorAtMostHalfAnLsb) {
  const SensorSpec spec = SensorSpec::capacitive();
  Sensor sensor(spec, 1.0 / 30e3, 1);
  const double lsb = 20.0 / 65536.0;
  double previous = -1e9;
  std::set<long> steps;
  // A slow ramp over +-12 um, 0.1 LSB per sample.
  for (double x = -12e-6; x <= 12e-6; x += 0.1 * lsb / 2e5) {
    const RawReading r = sensor.measure(x);
    ASSERT_FALSE(r.at_rail);
    const double code = (r.raw + 10.0) / lsb;
    ASSERT_NEAR(code, std::round(code), 1e-9) << "not on the code grid at x = " << x;
    ASSERT_LE(std::abs(r.raw - 2e5 * x), 0.5 * lsb * (1.0 + 1e-9));
    if (previous > -1e9) steps.insert(std::lround((r.raw - previous) / lsb * 1e6));
    previous = r.raw;
  }
  // A monotonic ramp finer than the LSB only ever moves by 0 or one LSB.
  EXPECT_EQ(steps, (std::set<long>{0, 1000000}));
}

TEST(Sensor, ConverterClipsAtItsRailsAndSaysSo) {
  Sensor sensor(SensorSpec::capacitive(), 1.0 / 30e3, 1);
  const double lsb = 20.0 / 65536.0;
  const RawReading hi = sensor.measure(60e-6);
  EXPECT_TRUE(hi.at_rail);
  EXPECT_DOUBLE_EQ(hi.raw, 10.0 - lsb);  // highest code of a bipolar converter
  const RawReading lo = sensor.measure(-60e-6);
  EXPECT_TRUE(lo.at_rail);
  EXPECT_DOUBLE_EQ(lo.raw, -10.0);
  EXPECT_FALSE(sensor.measure(49e-6).at_rail);
}

TEST(Sensor, NoiseStandardDeviationIsDensityTimesRootHalfTheSampleRate) {
  SensorSpec spec = SensorSpec::capacitive();
  spec.adc_bits = 0;           // the noise alone
  spec.noise_density = 20e-6;  // V / sqrt(Hz)
  const double fs = 30e3;
  const double sigma = 20e-6 * std::sqrt(fs / 2.0);  // 2.449 mV: one-sided band 0..fs/2
  Sensor sensor(spec, 1.0 / fs, 42);
  EXPECT_DOUBLE_EQ(sensor.sigma_raw(), sigma);
  const std::size_t n = 200000;
  std::vector<double> v(n);
  double mean = 0.0;
  for (double& x : v) {
    x = sensor.measure(0.0).raw;
    mean += x;
  }
  const double nd = static_cast<double>(n);
  mean /= nd;
  double var = 0.0;
  double lag1 = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    var += (v[i] - mean) * (v[i] - mean);
    if (i > 0) lag1 += (v[i] - mean) * (v[i - 1] - mean);
  }
  const double s = std::sqrt(var / (nd - 1.0));
  // Five standard errors: of the mean sigma / sqrt(n), of the standard deviation
  // sigma / sqrt(2 (n - 1)) (0.16 % here), of a white lag-1 correlation 1 / sqrt(n).
  EXPECT_NEAR(mean, 0.0, 5.0 * sigma / std::sqrt(nd));
  EXPECT_NEAR(s, sigma, 5.0 * sigma / std::sqrt(2.0 * (nd - 1.0)));
  EXPECT_NEAR(lag1 / var, 0.0, 5.0 / std::sqrt(nd));
}

TEST(Sensor, SameSeedGivesIdenticalSamplesDifferentSeedDifferentOnes) {
  SensorSpec spec = SensorSpec::capacitive();
  spec.noise_density = 20e-6;
  Sensor a(spec, 1.0 / 30e3, 7);
  Sensor b(spec, 1.0 / 30e3, 7);
  Sensor c(spec, 1.0 / 30e3, 8);
  int differ = 0;
  std::vector<double> first;
  for (int i = 0; i < 1000; ++i) {
    const double x = 1e-6 * std::sin(0.01 * i);
    const double ra = a.measure(x).raw;
    first.push_back(ra);
    ASSERT_EQ(ra, b.measure(x).raw) << "sample " << i;
    if (ra != c.measure(x).raw) ++differ;
  }
  // sigma = 2.45 mV = 8 LSB: two independent streams land on the same code with probability
  // LSB / (2 sqrt(pi) sigma) = 3.5 %, so about 965 of 1000 differ (binomial sd 6).
  EXPECT_GT(differ, 900);
  a.reset();  // a reopened backend repeats its run
  for (std::size_t i = 0; i < first.size(); ++i)
    ASSERT_EQ(a.measure(1e-6 * std::sin(0.01 * static_cast<double>(i))).raw, first[i]);
}

TEST(Sensor, BackendDeliversQuantisedNoisyPositionInMetres) {
  PiezoStageSpec spec;
  spec.sensor.noise_density = 20e-6;
  SimConfig cfg{3, {{"stage", spec}}, {}};
  SimBackend a(cfg, 1.0 / 30e3);
  SimBackend b(cfg, 1.0 / 30e3);
  cfg.seed = 4;
  SimBackend c(cfg, 1.0 / 30e3);
  for (SimBackend* x : {&a, &b, &c}) x->open();
  std::vector<Sample> sa(a.inputs().size()), sb(sa.size()), sc(sa.size());
  const std::vector<double> u(a.outputs().size(), 0.0);
  const double lsb_m = 20.0 / 65536.0 * 5e-6;
  int differ = 0;
  int x_equals_y = 0;
  for (int k = 0; k < 2000; ++k) {
    ASSERT_TRUE(a.read_inputs(sa).ok());
    ASSERT_TRUE(b.read_inputs(sb).ok());
    ASSERT_TRUE(c.read_inputs(sc).ok());
    for (std::size_t i = 0; i < 2; ++i) {  // stage.x.position, stage.y.position
      ASSERT_EQ(sa[i].value, sb[i].value);
      ASSERT_EQ(sa[i].status, SampleStatus::kOk);
      const double code = sa[i].value / lsb_m;
      ASSERT_NEAR(code, std::round(code), 1e-6);  // 0 V is a code: the grid is centred on 0
      if (sa[i].value != sc[i].value) ++differ;
    }
    if (sa[0].value == sa[1].value) ++x_equals_y;
    ASSERT_TRUE(a.write_outputs(u).ok());
    ASSERT_TRUE(b.write_outputs(u).ok());
    ASSERT_TRUE(c.write_outputs(u).ok());
  }
  // Same-code probability 3.5 % (see above): about 3860 of 4000 differ, sd 12.
  EXPECT_GT(differ, 3600);
  // x and y carry independent noise: their streams are derived from the channel names.
  EXPECT_LT(x_equals_y, 200);
}

}  // namespace
}  // namespace nanoloop::hal
