// The figures of `nanoloop design`, `simulate` and `move` as a scientist reads them: every y axis
// names its quantity and unit, no two labels of a panel overlap, no legend lies on the data, the
// phase is unwrapped, the step panel spans the response, time starts where the move starts.
// Checked on the rendered SVG (text positions, polylines) and on the figure's own data.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/controllers/positive_feedback.hpp"
#include "nanoloop/daemon/design_command.hpp"
#include "nanoloop/daemon/simulate_command.hpp"
#include "nanoloop/daemon/svg_plot.hpp"

namespace nanoloop::daemon {
namespace {

namespace c = nanoloop::controllers;
using nlohmann::json;

// ---- reading the SVG back ------------------------------------------------------------------
struct Box {
  double x0, y0, x1, y1;
};

struct Text {
  std::string text;
  Box box;
};

std::string attr(const std::string& tag, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const auto at = tag.find(key);
  if (at == std::string::npos) return "";
  const auto from = at + key.size();
  return tag.substr(from, tag.find('"', from) - from);
}

// Characters as drawn: an entity (&amp;) is one, a UTF-8 sequence is one.
std::size_t glyphs(const std::string& s) {
  std::size_t n = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '&') i = s.find(';', i);
    if ((static_cast<unsigned char>(s[i]) & 0xC0U) != 0x80U) ++n;
  }
  return n;
}

// The text elements of each panel with their boxes: an average sans-serif glyph is about
// 0.55 em wide, the ascent 0.7 em, the descent 0.2 em (font sizes from the stylesheet: panel
// title 12 px, tick, reference and marker labels 10 px, the rest 11 px).
std::vector<std::vector<Text>> panel_texts(const std::string& svg) {
  std::vector<std::vector<Text>> panels;
  std::vector<std::string> groups;
  for (std::size_t pos = svg.find('<'); pos != std::string::npos; pos = svg.find('<', pos + 1)) {
    const std::string tag = svg.substr(pos, svg.find('>', pos) - pos + 1);
    if (tag.rfind("<g", 0) == 0) {
      groups.push_back(attr(tag, "class"));
      if (groups.back() == "panel") panels.emplace_back();
    } else if (tag.rfind("</g", 0) == 0) {
      if (!groups.empty()) groups.pop_back();
    } else if (tag.rfind("<text", 0) == 0 && !panels.empty() &&
               std::find(groups.begin(), groups.end(), "panel") != groups.end()) {
      const std::string cls = attr(tag, "class");
      const std::string in = groups.empty() ? "" : groups.back();
      const double fs = cls == "pt"                                 ? 12.0
                        : (cls == "ml" || in == "tl" || in == "rl") ? 10.0
                                                                    : 11.0;
      const auto close = svg.find("</text>", pos);
      const std::string body = svg.substr(pos + tag.size(), close - pos - tag.size());
      const double x = std::stod(attr(tag, "x")), y = std::stod(attr(tag, "y"));
      const double w = 0.55 * fs * static_cast<double>(glyphs(body));
      const std::string anchor = attr(tag, "text-anchor");
      const double x0 = anchor == "middle" ? x - w / 2 : anchor == "end" ? x - w : x;
      Box b{x0, y - 0.7 * fs, x0 + w, y + 0.2 * fs};
      if (!attr(tag, "transform").empty())
        b = {x - 0.7 * fs, y - w / 2, x + 0.2 * fs, y + w / 2};  // rotate(-90)
      panels.back().push_back({body, b});
    }
  }
  return panels;
}

bool overlap(const Box& a, const Box& b) {
  return a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
}

// "'0 dB' over '-3 dB' in panel 0" for every pair of overlapping labels.
std::vector<std::string> collisions(const std::string& svg) {
  std::vector<std::string> out;
  const auto panels = panel_texts(svg);
  for (std::size_t p = 0; p < panels.size(); ++p)
    for (std::size_t i = 0; i < panels[p].size(); ++i)
      for (std::size_t j = i + 1; j < panels[p].size(); ++j)
        if (overlap(panels[p][i].box, panels[p][j].box))
          out.push_back("'" + panels[p][i].text + "' over '" + panels[p][j].text + "' in panel " +
                        std::to_string(p));
  return out;
}

struct XY {
  double x, y;
};

// Liang-Barsky: does segment a-b touch box?
bool crosses(const Box& b, XY a, XY c) {
  double t0 = 0, t1 = 1;
  const double dx = c.x - a.x, dy = c.y - a.y;
  const double p[4] = {-dx, dx, -dy, dy}, q[4] = {a.x - b.x0, b.x1 - a.x, a.y - b.y0, b.y1 - a.y};
  for (int i = 0; i < 4; ++i) {
    if (p[i] == 0) {
      if (q[i] < 0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0)
      t0 = std::max(t0, t);
    else
      t1 = std::min(t1, t);
    if (t0 > t1) return false;
  }
  return true;
}

// Legends that a polyline of their own panel passes through.
std::vector<std::string> covered_legends(const std::string& svg) {
  std::vector<std::string> out;
  std::size_t panel = 0;
  for (std::size_t start = svg.find("<g class=\"panel\">"); start != std::string::npos; ++panel) {
    const std::size_t end = svg.find("<g class=\"panel\">", start + 1);
    const std::string part =
        svg.substr(start, end == std::string::npos ? std::string::npos : end - start);
    start = end;
    const auto lg = part.find("<rect class=\"lg\"");
    if (lg == std::string::npos) continue;
    const std::string tag = part.substr(lg, part.find('>', lg) - lg);
    const double x = std::stod(attr(tag, "x")), y = std::stod(attr(tag, "y"));
    const Box box{x, y, x + std::stod(attr(tag, "width")), y + std::stod(attr(tag, "height"))};
    for (std::size_t pl = part.find("<polyline"); pl != std::string::npos && pl < lg;
         pl = part.find("<polyline", pl + 1)) {
      std::istringstream pts(attr(part.substr(pl, part.find('>', pl) - pl), "points"));
      std::string pair;
      std::vector<XY> v;
      while (pts >> pair)
        v.push_back({std::stod(pair.substr(0, pair.find(','))),
                     std::stod(pair.substr(pair.find(',') + 1))});
      for (std::size_t k = 0; k + 1 < v.size(); ++k)
        if (crosses(box, v[k], v[k + 1])) {
          out.push_back("panel " + std::to_string(panel));
          break;
        }
    }
  }
  return out;
}

std::vector<std::string> y_labels(const Figure& f) {
  std::vector<std::string> out;
  for (const Panel& p : f.panels) out.push_back(p.y_label);
  return out;
}

// ---- the renderer's own guarantees ------------------------------------------------------------
TEST(Plots, ReferenceLineAndMarkerLabelsDoNotOverlap) {
  // 0 dB and -3 dB on a -80..80 dB axis are 4 px apart; two markers side by side.
  Panel p;
  p.log_x = true;
  p.y_min = -80;
  p.y_max = 80;
  p.series = {{"|L|", {1, 10, 100, 1000}, {40, 20, 0, -20}}};
  p.hlines = {{0.0, "0 dB"}, {-3.0, "-3 dB"}};
  p.vlines = {{100.0, "crossover 100 Hz"}, {110.0, "design fc 110 Hz"}};
  p.markers = {{100.0, 0.0, "PM 45 deg"}, {105.0, -3.0, "BW 105 Hz"}};
  Figure f;
  f.panels = {p};
  const std::string svg = render_svg(f);
  for (const char* label : {">0 dB<", ">-3 dB<", ">crossover 100 Hz<", ">design fc 110 Hz<",
                            ">PM 45 deg<", ">BW 105 Hz<"})
    EXPECT_NE(svg.find(label), std::string::npos) << label;
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
}

TEST(Plots, AnAutoLegendKeepsOffTheData) {
  Panel p;
  p.legend = LegendPlace::kAuto;
  // Through the top-right corner (where a legend goes by default) and the bottom-left one.
  p.series = {{"rising", {0, 1}, {0, 1}}, {"flat", {0, 1}, {0.5, 0.5}}};
  Figure f;
  f.panels = {p};
  EXPECT_TRUE(covered_legends(render_svg(f)).empty());
  // A sine fills every corner: the axis makes room above it.
  std::vector<double> t, y;
  for (int i = 0; i <= 400; ++i) {
    t.push_back(i * 0.01);
    y.push_back(std::sin(2 * M_PI * t.back()));
  }
  f.panels[0].series = {{"sine", t, y}, {"cosine", t, std::vector<double>(y.rbegin(), y.rend())}};
  const std::string svg = render_svg(f);
  EXPECT_NE(svg.find("class=\"lg\""), std::string::npos);
  EXPECT_TRUE(covered_legends(svg).empty());
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
}

TEST(Plots, ALegendOnTheRightNarrowsThePlotArea) {
  Panel p;
  p.legend = LegendPlace::kRight;
  p.series = {{"measurement", {0, 1}, {0, 1}}};
  Figure f;
  f.panels = {p};
  const Rect r = plot_area(f, 0);
  EXPECT_LT(r.width, 640 - layout::kMarginLeft - layout::kMarginRight -
                         11 * layout::kCharEm * layout::kTextFontPx);
  const std::string svg = render_svg(f);
  const auto lg = svg.find("<rect class=\"lg\"");
  ASSERT_NE(lg, std::string::npos);
  EXPECT_GE(std::stod(attr(svg.substr(lg, 120), "x")), r.x + r.width);
}

// ---- nanoloop design --plot ---------------------------------------------------------------------
DesignReport fsm_report() {
  c::PidAlphaSpec spec;  // paper 000: K 12.45, w0 130.1 rad/s, zeta 0.06 (defaults), T 100 us
  spec.plant.delay_s = 1e-4;
  spec.fc_hz = 400;
  spec.alpha = 3;
  spec.i_taming_hz = 1;
  const c::PidAlphaDesign d = c::design_pid_alpha(spec);
  json j;
  j["plant"] = {{"K", spec.plant.K},
                {"w0_rad_s", spec.plant.w0_rad_s},
                {"zeta", spec.plant.zeta},
                {"delay_s", 1e-4}};
  j["spec"] = {{"fc_hz", 400.0}, {"alpha", 3.0}, {"i_taming_hz", 1.0}};
  c::Loop loop(d.plant, d.two_dof());
  return {"pid-alpha", j, loop, loop.analyze()};
}

DesignReport pvpf_report() {
  // Paper 002 eq (25) on the four modes of eq (15), as README's example.
  c::PositiveFeedbackSpec s;
  s.kind = c::PositiveFeedbackKind::kPvpf;
  s.modes = {{1.024e7, 99, 2.025e7},
             {1e4, 7.76, 6.026e7},
             {62500, 13.01, 6.61e7},
             {122500, 15.86, 9.83e7}};
  s.delay_s = 105e-6;
  s.kt = 1771;
  s.n1 = -9450;
  s.n0 = 7.123e7;
  s.d1 = 1.298e4;
  s.d0 = 9.687e7;
  const c::PositiveFeedbackDesign d = c::design_positive_feedback(s);
  json j;
  j["plant"] = {{"delay_s", s.delay_s}};
  j["coefficients"] = {{"kt", s.kt}, {"n1", s.n1}, {"n0", s.n0}, {"d1", s.d1}, {"d0", s.d0}};
  c::Loop loop(d.plant, d.two_dof());
  return {"pvpf", j, loop, loop.analyze()};
}

const Panel& panel_titled(const Figure& f, const std::string& start) {
  for (const Panel& p : f.panels)
    if (p.title.rfind(start, 0) == 0) return p;
  ADD_FAILURE() << "no panel '" << start << "'";
  static const Panel none;
  return none;
}

void expect_continuous_phase(const Figure& f) {
  const Panel& ph = panel_titled(f, "Phase of L");
  ASSERT_FALSE(ph.series.empty());
  const std::vector<double>& y = ph.series[0].y;
  for (std::size_t k = 1; k < y.size(); ++k)
    ASSERT_LT(std::abs(y[k] - y[k - 1]), 180.0)
        << "phase jumps between points " << k - 1 << " and " << k;
  // The whole curve is inside the panel's range (nothing clipped off at +-180 or 360).
  for (double v : y) {
    ASSERT_GE(v, *ph.y_min);
    ASSERT_LE(v, *ph.y_max);
  }
}

TEST(Plots, DesignFigureOfTheFsmLoop) {
  const DesignReport r = fsm_report();
  const Figure f = design_figure(r);
  EXPECT_NE(f.title.find("pid-alpha (alpha 3, fc_hz 400, i_taming_hz 1)"), std::string::npos)
      << f.title;
  for (const std::string& y : y_labels(f)) EXPECT_FALSE(y.empty());
  EXPECT_EQ(panel_titled(f, "Loop L").y_label, "magnitude [dB]");
  EXPECT_EQ(panel_titled(f, "Phase of L").y_label, "phase [deg]");
  expect_continuous_phase(f);
  // The crossover label says it is the measured one, and the design's fc is marked apart.
  const Panel& mag = panel_titled(f, "Loop L");
  ASSERT_GE(mag.vlines.size(), 2u);
  EXPECT_EQ(mag.vlines[0].label,
            fmt::format("measured crossover {:.1f} Hz", r.analysis.crossover_hz));
  EXPECT_EQ(mag.vlines[1].label, "design fc 400 Hz");
  // The step panel spans the response: 3 to 10 settling times (the analysis simulates ~100).
  const Panel& st = panel_titled(f, "Step response");
  ASSERT_TRUE(st.x_max.has_value());
  const double ts_ms = r.analysis.step.settling_time_s * 1e3;
  EXPECT_GE(*st.x_max / ts_ms, 3.0);
  EXPECT_LE(*st.x_max / ts_ms, 10.0);
  // One gain crossover: no Nyquist panel; a plant/controller panel.
  EXPECT_EQ(f.panels.size(), 4u);
  EXPECT_EQ(panel_titled(f, "Plant P").series.size(), 2u);
  const std::string svg = render_svg(f);
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
  EXPECT_TRUE(covered_legends(svg).empty()) << ::testing::PrintToString(covered_legends(svg));
}

TEST(Plots, DesignFigureOfThePvpfLoopHasItsNyquistPlot) {
  const DesignReport r = pvpf_report();
  ASSERT_GT(r.analysis.gain_crossovers_hz.size(), 1u);
  ASSERT_LT(r.analysis.phase_margin_deg, 0.0) << "the signed margin this figure must explain";
  const Figure f = design_figure(r);
  expect_continuous_phase(f);
  const Panel& ny = panel_titled(f, "Nyquist plot of L");
  EXPECT_EQ(ny.x_label, "Re L");
  EXPECT_EQ(ny.y_label, "Im L");
  bool minus_one = false;
  for (const Marker& m : ny.markers)
    minus_one = minus_one || (m.x == -1.0 && m.y == 0.0 && m.label == "-1");
  EXPECT_TRUE(minus_one);
  // The margin is shown as a margin (its size), with the side it is on.
  bool pm = false;
  for (const Marker& m : panel_titled(f, "Phase of L").markers)
    pm = pm ||
         m.label == fmt::format("PM {:.1f} deg (lag side)", std::abs(r.analysis.phase_margin_deg));
  EXPECT_TRUE(pm);
  const std::string svg = render_svg(f);
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
  EXPECT_TRUE(covered_legends(svg).empty()) << ::testing::PrintToString(covered_legends(svg));
}

// ---- simulate / move --plot -----------------------------------------------------------------
// A record as `nanoloop move` builds it from telemetry: loop time 12.5 s at the move's start.
SimulationResult move_record(bool trip) {
  SimulationResult r;
  r.trajectory = Trajectory::step(1e-4);
  r.rate_hz = 50000;
  r.duration_s = 0.01;
  r.status_column = "state";
  AxisTrace t;
  t.name = "x";
  t.units = {"angle", "rad", "current", "A"};
  for (int k = 0; k < 500; ++k) {
    const double tk = 12.5 + k / 50000.0;
    t.t_s.push_back(tk);
    t.reference.push_back(1e-4);
    const double y = 1e-4 * (1 - std::exp(-k / 50.0) * std::cos(k / 20.0));
    t.measurement.push_back(y);
    t.error.push_back(1e-4 - y);
    t.output.push_back(0.3 * std::exp(-k / 50.0));
    t.sensor_status.push_back(trip && k >= 300 ? 3 : 2);
  }
  r.axes.push_back(t);
  if (trip) mark_trips_from_states(r, [](std::size_t) { return FaultCause::kFollowingError; });
  return r;
}

TEST(Plots, TimePlotsNameQuantityAndUnitAndStartAtTheMove) {
  const Figure f = simulation_figure(move_record(false), "move");
  ASSERT_EQ(f.panels.size(), 3u);
  EXPECT_EQ(f.panels[0].y_label, "angle [rad]");
  EXPECT_EQ(f.panels[1].y_label, "error [rad]");
  EXPECT_EQ(f.panels[2].y_label, "output [A]");
  for (const Panel& p : f.panels) {
    EXPECT_EQ(p.x_label, "time since the move started [ms]");
    EXPECT_EQ(p.series[0].x.front(), 0.0) << "not the loop time 12.5 s";
    EXPECT_NEAR(p.series[0].x.back(), 499 / 50.0, 1e-9);
  }
  const std::string svg = render_svg(f);
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
  EXPECT_TRUE(covered_legends(svg).empty()) << ::testing::PrintToString(covered_legends(svg));
}

TEST(Plots, ATripIsMarkedWhereItHappened) {
  const Figure f = simulation_figure(move_record(true), "move");
  for (const Panel& p : f.panels) {
    ASSERT_EQ(p.vlines.size(), 1u) << p.title;
    EXPECT_NEAR(p.vlines[0].x, 300 / 50.0, 1e-9);  // 6 ms into the move
    EXPECT_EQ(p.vlines[0].label, "TRIP: following_error");
  }
  EXPECT_NE(f.notes.back().find("axis x tripped: following_error"), std::string::npos)
      << f.notes.back();
  const std::string svg = render_svg(f);
  EXPECT_TRUE(collisions(svg).empty()) << ::testing::PrintToString(collisions(svg));
}

TEST(Plots, AMoveThatNeverSettlesSaysSoWithoutAUnit) {
  SimulationResult r = move_record(false);
  for (double& y : r.axes[0].measurement) y = 0.0;  // stuck: never inside the 2 % band
  const Figure f = simulation_figure(r, "stuck");
  ASSERT_FALSE(f.notes.empty());
  EXPECT_NE(f.notes[0].find("settling (2 %) never"), std::string::npos) << f.notes[0];
  EXPECT_EQ(f.notes[0].find("never ms"), std::string::npos) << f.notes[0];
}

}  // namespace
}  // namespace nanoloop::daemon
