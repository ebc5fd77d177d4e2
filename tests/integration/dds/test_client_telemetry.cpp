// The client's telemetry bookkeeping, without DDS: loss from sequence numbers, records, where a
// move begins in a record, the CSV of `nanoloop record`, and a Session that finds no daemon.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "nanoloop/daemon/client/commands.hpp"
#include "nanoloop/daemon/client/session.hpp"
#include "nanoloop/daemon/client/telemetry.hpp"

namespace {

using namespace nanoloop::daemon;
using namespace nanoloop::daemon::client;

TelemetryRecord ramp_record(std::uint64_t first_seq, std::size_t n, double ref_from_k,
                            std::size_t k_move) {
  TelemetryRecord r({"x", "y"});
  for (std::size_t k = 0; k < n; ++k) {
    const double ref = k >= k_move ? ref_from_k : 0.0;
    const AxisValues a[2] = {{ref, 0.5 * ref, 0.5 * ref, 1.0, nanoloop_msg_RUNNING},
                             {0.0, 0.0, 0.0, 0.0, nanoloop_msg_RUNNING}};
    EXPECT_TRUE(r.push(first_seq + k, static_cast<double>(first_seq + k) * 2e-5, a, 2));
  }
  return r;
}

TEST(SequenceTracker, CountsEveryMissingNumberAndEachRunOfThem) {
  SequenceTracker s;
  for (std::uint64_t q : {10u, 11u, 12u, 15u, 16u, 20u}) s.observe(q);
  EXPECT_EQ(s.received(), 6u);
  EXPECT_EQ(s.lost(), 2u + 3u);  // 13, 14 and 17, 18, 19
  EXPECT_EQ(s.gaps(), 2u);
  EXPECT_EQ(s.backwards(), 0u);
  EXPECT_EQ(*s.first(), 10u);
  EXPECT_EQ(*s.last(), 20u);
}

TEST(SequenceTracker, ARestartedDaemonIsCountedApartNotAsLoss) {
  SequenceTracker s;
  for (std::uint64_t q : {1000u, 1001u, 0u, 1u, 2u}) s.observe(q);
  EXPECT_EQ(s.lost(), 0u);
  EXPECT_EQ(s.backwards(), 1u);
  EXPECT_EQ(*s.last(), 2u);
}

TEST(TelemetryRecord, RefusesASampleWithAnotherAxisCountAndAppendsInOrder) {
  TelemetryRecord r({"x"});
  const AxisValues two[2] = {};
  EXPECT_FALSE(r.push(0, 0.0, two, 2));
  EXPECT_TRUE(r.empty());
  TelemetryRecord a = ramp_record(0, 5, 1.0, 2);
  a.append(ramp_record(5, 5, 1.0, 0));
  ASSERT_EQ(a.size(), 10u);
  EXPECT_EQ(a.seq(9), 9u);
  EXPECT_EQ(a.sequence().lost(), 0u);
  EXPECT_DOUBLE_EQ(a.measurement(3, 0), 0.5);
  EXPECT_EQ(a.state(3, 1), 2);
  a.drop_front(4);
  EXPECT_EQ(a.seq(0), 4u);
  a.truncate(3);
  EXPECT_EQ(a.size(), 3u);
  EXPECT_EQ(a.seq(2), 6u);
}

TEST(TelemetryRecord, KeepsEachSamplesDeadlineThroughAppendDropAndTruncate) {
  // due_ns: the cycle's deadline, one period (20 us at 50 kHz) apart; the HDF5 file's due_ns.
  const auto deadlines = [](std::uint64_t first, std::size_t n) {
    TelemetryRecord r({"x"});
    for (std::size_t k = 0; k < n; ++k) {
      const AxisValues a[1] = {};
      EXPECT_TRUE(r.push(first + k, 0.0, a, 1, 1'000'000'000u + (first + k) * 20'000u));
    }
    return r;
  };
  TelemetryRecord r = deadlines(0, 4);
  r.append(deadlines(4, 4));
  r.drop_front(3);
  r.truncate(4);
  ASSERT_EQ(r.size(), 4u);
  for (std::size_t k = 0; k < r.size(); ++k)
    EXPECT_EQ(r.due_ns(k), 1'000'000'000u + r.seq(k) * 20'000u) << k;
}

TEST(FindMoveStart, AStepStartsAtItsJumpOtherKindsOneSampleBefore) {
  const TelemetryRecord r = ramp_record(100, 20, 1e-4, 7);
  // A step's first cycle already has the new reference.
  EXPECT_EQ(find_move_start(r, {0}, {0.0}, 3, false), std::optional<std::size_t>(7));
  // A smooth step (ramp, ...) samples its start position at t = 0: the cycle before belongs to it.
  EXPECT_EQ(find_move_start(r, {0}, {0.0}, 3, true), std::optional<std::size_t>(6));
  // Not moved (yet): nothing.
  EXPECT_EQ(find_move_start(r, {1}, {0.0}, 0, false), std::nullopt);
}

TEST(ToSimulationResult, TakesAsManySamplesAsSimulateWouldForTheWindow) {
  const TelemetryRecord r = ramp_record(0, 10000, 1e-4, 100);
  const SimulationResult s =
      to_simulation_result(r, {0}, {0.0}, 100, 0.1, 2e-5, Trajectory::step(1e-4), 50000);
  ASSERT_EQ(s.axes.size(), 1u);
  EXPECT_EQ(s.cycles, 5000u);  // llround(0.1 s * 50 kHz), as `nanoloop simulate --duration 0.1`
  EXPECT_EQ(s.axes[0].t_s.size(), 5000u);
  EXPECT_DOUBLE_EQ(s.axes[0].reference.front(), 1e-4);
  EXPECT_DOUBLE_EQ(s.axes[0].start_reference, 0.0);
  EXPECT_EQ(s.axes[0].name, "x");
  // `move --csv` writes simulate's CSV; its last column per axis is the axis state here.
  const std::string csv = ::testing::TempDir() + "move_result.csv";
  write_csv(s, csv);
  std::ifstream f(csv);
  std::string header;
  std::getline(f, header);
  EXPECT_EQ(header, "t_s,x_reference,x_measurement,x_error,x_output,x_state");
  // Then the '#' block: the legend of the state numbers.
  std::string line, comments;
  while (std::getline(f, line) && line.rfind('#', 0) == 0) comments += line + "\n";
  EXPECT_NE(comments.find("# *_state: axis state, 0 DISABLED, 1 ARMED, 2 RUNNING, 3 FAULT\n"),
            std::string::npos)
      << comments;
}

TEST(RecordCsv, HasOneHeaderAndOneExactLinePerSample) {
  TelemetryRecord r({"x", "y"});
  const AxisValues a[2] = {{0.1, 1.0 / 3.0, -2e-7, 1.5, nanoloop_msg_RUNNING},
                           {0.0, 0.0, 0.0, 0.0, nanoloop_msg_FAULT}};
  ASSERT_TRUE(r.push(41, 0.00082, a, 2));
  ASSERT_TRUE(r.push(42, 0.00084, a, 2));
  const std::string path = ::testing::TempDir() + "client_record.csv";
  write_csv(r, path, {}, {"units: rad", "second line"});
  std::ifstream f(path);
  std::string header, c1, c2, l1, l2, extra;
  std::getline(f, header);
  std::getline(f, c1);
  std::getline(f, c2);
  EXPECT_EQ(c1, "# units: rad");
  EXPECT_EQ(c2, "# second line");
  std::getline(f, l1);
  std::getline(f, l2);
  EXPECT_FALSE(std::getline(f, extra));
  EXPECT_EQ(header,
            "seq,t_s,x_reference,x_measurement,x_error,x_output,x_state,y_reference,y_measurement,"
            "y_error,y_output,y_state");
  EXPECT_EQ(l1.substr(0, 8), "41,0.000");
  // The doubles read back bit for bit.
  std::stringstream ss(l1);
  std::string cell;
  std::vector<std::string> cells;
  while (std::getline(ss, cell, ',')) cells.push_back(cell);
  ASSERT_EQ(cells.size(), 12u);
  EXPECT_EQ(std::strtod(cells[3].c_str(), nullptr), 1.0 / 3.0);
  EXPECT_EQ(cells[6], "2");
  EXPECT_EQ(cells[11], "3");
  write_csv(r, path, {"y"});
  std::ifstream g(path);
  std::getline(g, header);
  EXPECT_EQ(header, "seq,t_s,y_reference,y_measurement,y_error,y_output,y_state");
  EXPECT_THROW(write_csv(r, path, {"z"}), std::runtime_error);
}

TEST(Session, NamesTheDaemonAndDomainThatDidNotAnswer) {
  const std::string uri = std::string("file://") + NANOLOOP_CONFIG_DIR + "/cyclonedds-loopback.xml";
  setenv("CYCLONEDDS_URI", uri.c_str(), 1);
  Session s(Endpoint{"ghost", 229, 0.3, {}});
  try {
    (void)s.command(nanoloop_msg_ARM, "all");
    FAIL() << "a command to nobody returned";
  } catch (const ClientError& e) {
    EXPECT_EQ(e.exit_code(), kExitNoReply);
    EXPECT_NE(std::string(e.what()).find(
                  "no reply from daemon 'ghost' on domain 229 within 0.3 s — is nanoloopd running? "
                  "(status shows the daemons it can see)"),
              std::string::npos)
        << e.what();
  }
}

// ---- ExcitationCapture: a run's samples out of telemetry ----------------------------------

// A run of `d` (one value per cycle) on axis x starting at seq `s0`, 3 idle samples before it and
// 2 fade samples after it; `drop` lists the seqs the network lost.
TelemetryRecord excitation_record(const std::vector<double>& d, std::uint64_t s0,
                                  const std::vector<std::uint64_t>& drop) {
  TelemetryRecord r({"x"});
  const auto push = [&](std::uint64_t seq, double e, bool active) {
    if (std::find(drop.begin(), drop.end(), seq) != drop.end()) return;
    const AxisValues a[1] = {{0.0, 10.0 * e + 1.0, 0.0, e + 2.0, nanoloop_msg_RUNNING, e, active}};
    EXPECT_TRUE(r.push(seq, static_cast<double>(seq) * 1e-4, a, 1));
  };
  for (std::uint64_t k = 3; k > 0; --k) push(s0 - k, 0.0, false);
  for (std::size_t n = 0; n < d.size(); ++n) push(s0 + n, d[n], true);
  push(s0 + d.size(), 0.5 * d.back(), false);
  push(s0 + d.size() + 1, 0.0, false);
  return r;
}

std::vector<double> test_signal(std::size_t n) {
  std::vector<double> d;
  for (std::size_t k = 0; k < n; ++k)
    d.push_back(std::sin(0.37 * static_cast<double>(k) + 0.1 * static_cast<double>(k * k)));
  return d;
}

TEST(ExcitationCapture, ALostSampleIsAnInvalidSlotAtItsIndexAndTheRestKeepTheirPlace) {
  const std::vector<double> d = test_signal(200);
  ExcitationCapture c(0, d);
  const TelemetryRecord r = excitation_record(d, 1000, {1050, 1051, 1120});
  // In two drains, split inside the run.
  TelemetryRecord a({"x"}), b({"x"});
  for (std::size_t k = 0; k < r.size(); ++k) {
    const AxisValues v = r.axis(k, 0);
    (k < 80 ? a : b).push(r.seq(k), r.t_s(k), &v, 1);
  }
  c.add(a);
  EXPECT_TRUE(c.started());
  EXPECT_FALSE(c.done());
  c.add(b);
  ASSERT_TRUE(c.done());
  EXPECT_FALSE(c.ended_early());
  EXPECT_EQ(c.first_seq(), 1000u);
  const IdentRecord rec = c.record(10000.0);
  ASSERT_EQ(rec.d.size(), 200u);
  EXPECT_EQ(c.lost(), 3u);
  for (std::size_t n = 0; n < 200; ++n) {
    const bool lost = n == 50 || n == 51 || n == 120;
    EXPECT_EQ(rec.valid[n], lost ? 0 : 1) << n;
    if (lost) continue;
    EXPECT_EQ(rec.d[n], d[n]) << n;
    EXPECT_EQ(rec.y[n], 10.0 * d[n] + 1.0) << n;
    EXPECT_EQ(rec.u[n], d[n] + 2.0) << n;
  }
}

TEST(ExcitationCapture, LostFirstSamplesArePlacedByTheRunsOwnSignal) {
  const std::vector<double> d = test_signal(300);
  ExcitationCapture c(0, d);
  c.add(excitation_record(d, 500, {498, 499, 500, 501, 502}));  // the start and 4 more lost
  ASSERT_TRUE(c.done());
  EXPECT_FALSE(c.ambiguous());
  EXPECT_EQ(c.first_seq(), 500u);
  const IdentRecord rec = c.record(10000.0);
  ASSERT_EQ(rec.d.size(), 300u);
  for (std::size_t n = 0; n < 3; ++n) EXPECT_EQ(rec.valid[n], 0) << n;
  EXPECT_EQ(rec.valid[3], 1);
  EXPECT_EQ(rec.d[3], d[3]);
  // A periodic signal whose whole first period was lost (and whose end is not yet in) cannot be
  // placed: said so.
  std::vector<double> periodic;
  for (int k = 0; k < 400; ++k) periodic.push_back(d[static_cast<std::size_t>(k % 10)]);
  ExcitationCapture p(0, periodic);
  p.add(excitation_record(periodic, 500,
                          {497, 498, 499, 500, 501, 502, 503, 504, 505, 506, 507, 508}));
  EXPECT_TRUE(p.ambiguous());
}

TEST(ExcitationCapture, ATripOrAStopEndsTheRunEarly) {
  const std::vector<double> d = test_signal(100);
  TelemetryRecord r({"x"});
  for (std::uint64_t k = 0; k < 60; ++k) {
    const bool run = k >= 10;
    const AxisValues v = {0.0,
                          0.0,
                          0.0,
                          0.0,
                          k < 40 ? nanoloop_msg_RUNNING : nanoloop_msg_FAULT,
                          run && k < 40 ? d[k - 10] : 0.0,
                          run && k < 40};
    r.push(k, 0.0, &v, 1);
  }
  ExcitationCapture c(0, d);
  c.add(r);
  EXPECT_TRUE(c.done());
  EXPECT_TRUE(c.ended_early());
  EXPECT_TRUE(c.tripped());
  EXPECT_EQ(c.samples(), 30u);
}

}  // namespace
