#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanoloop/daemon/svg_plot.hpp"

namespace nanoloop::daemon {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

std::size_t count(const std::string& haystack, const std::string& needle) {
  std::size_t n = 0;
  for (auto pos = haystack.find(needle); pos != std::string::npos;
       pos = haystack.find(needle, pos + needle.size())) {
    ++n;
  }
  return n;
}

// The points="..." attributes of all polylines, in document order.
std::vector<std::string> polyline_points(const std::string& svg) {
  std::vector<std::string> out;
  const std::string attr = " points=\"";
  for (auto pos = svg.find("<polyline"); pos != std::string::npos;
       pos = svg.find("<polyline", pos + 1)) {
    const auto end_tag = svg.find('>', pos);
    const auto begin = svg.find(attr, pos);
    if (begin == std::string::npos || begin > end_tag) continue;
    const auto first = begin + attr.size();
    out.push_back(svg.substr(first, svg.find('"', first) - first));
  }
  return out;
}

struct XY {
  double x, y;
};

std::vector<XY> parse_points(const std::string& attr) {
  std::vector<XY> pts;
  std::istringstream in(attr);
  std::string pair;
  while (in >> pair) {
    const auto comma = pair.find(',');
    pts.push_back({std::stod(pair.substr(0, comma)), std::stod(pair.substr(comma + 1))});
  }
  return pts;
}

Figure one_panel(Panel p) {
  Figure f;
  f.panels.push_back(std::move(p));
  return f;
}

Panel line_panel(std::vector<double> x, std::vector<double> y) {
  Panel p;
  p.title = "plant";
  p.series.push_back({"G", std::move(x), std::move(y)});
  return p;
}

// Layout arithmetic from svg_plot.hpp for the default 640 x 300 panel without a header:
// plot area x in [64, 624] (width 640 - 64 - 16 = 560), y in [28, 258] (height 300 - 28 - 42).
constexpr double kLeft = 64.0, kTop = 28.0, kWidth = 560.0, kHeight = 230.0;

TEST(SvgPlot, DocumentStartsWithSvgElementAndEndsWithItsClosingTag) {
  const std::string svg = render_svg(one_panel(line_panel({0, 1, 2}, {0, 1, 4})));
  EXPECT_EQ(svg.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0U);
  EXPECT_EQ(svg.substr(svg.size() - 7), "</svg>\n");
  EXPECT_EQ(count(svg, "<svg"), 1U);
  EXPECT_EQ(count(svg, "</svg>"), 1U);
}

TEST(SvgPlot, GroupTextAndClipTagsAreBalanced) {
  Figure f;
  f.title = "loop";
  f.notes = {"fc = 1 kHz", "PM = 60 deg"};
  f.columns = 2;
  for (int i = 0; i < 3; ++i) {
    Panel p = line_panel({1, 10, 100}, {0, -20, -40});
    p.log_x = true;
    p.vlines.push_back({10.0, "fc"});
    p.hlines.push_back({-3.0, "-3 dB"});
    p.markers.push_back({10.0, -20.0, "crossover"});
    f.panels.push_back(p);
  }
  const std::string svg = render_svg(f);
  EXPECT_EQ(count(svg, "<g ") + count(svg, "<g>"), count(svg, "</g>"));
  EXPECT_EQ(count(svg, "<text "), count(svg, "</text>"));
  EXPECT_EQ(count(svg, "<clipPath "), count(svg, "</clipPath>"));
  EXPECT_EQ(count(svg, "<clipPath "), 3U);
  EXPECT_EQ(count(svg, "<"), count(svg, ">")) << "no stray angle brackets from unescaped text";
}

TEST(SvgPlot, SameFigureRendersToSameBytes) {
  Panel p = line_panel({0.1, 0.2, 0.3}, {1.0 / 3.0, 2.0 / 3.0, 1.0});
  p.markers.push_back({0.2, 0.5, "m"});
  const Figure f = one_panel(p);
  EXPECT_EQ(render_svg(f), render_svg(f));
}

TEST(SvgPlot, FiniteSeriesIsOnePolyline) {
  const std::string svg = render_svg(one_panel(line_panel({0, 1, 2, 3}, {0, 1, 0, 1})));
  ASSERT_EQ(polyline_points(svg).size(), 1U);
  EXPECT_EQ(parse_points(polyline_points(svg)[0]).size(), 4U);
}

TEST(SvgPlot, NanSplitsSeriesIntoTwoPolylines) {
  const std::string svg =
      render_svg(one_panel(line_panel({0, 1, 2, 3, 4, 5}, {0, 1, kNaN, 1, 0, 1})));
  const auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_EQ(parse_points(lines[0]).size(), 2U);
  EXPECT_EQ(parse_points(lines[1]).size(), 3U);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
}

TEST(SvgPlot, InfinityInXOrYBreaksThePolylineAndNeverReachesTheOutput) {
  const std::string svg =
      render_svg(one_panel(line_panel({0, 1, 2, kInf, 4, 5, 6}, {0, 1, -kInf, 2, 0, 1, 0})));
  EXPECT_EQ(polyline_points(svg).size(), 2U);  // {0,1} and {4,5,6}
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
}

TEST(SvgPlot, IsolatedFinitePointBetweenGapsIsDrawnAsDot) {
  const std::string svg = render_svg(one_panel(line_panel({0, 1, 2, 3, 4}, {0, 1, kNaN, 2, kNaN})));
  EXPECT_EQ(polyline_points(svg).size(), 1U);
  EXPECT_EQ(count(svg, "r=\"1.5\""), 1U);
}

TEST(SvgPlot, PointsMapToHandComputedPixelsOnLinearAxes) {
  Panel p = line_panel({0, 5, 10, 2.5}, {0, 0.5, 1, 0.25});
  p.x_min = 0;
  p.x_max = 10;
  p.y_min = 0;
  p.y_max = 1;
  const auto lines = polyline_points(render_svg(one_panel(p)));
  ASSERT_EQ(lines.size(), 1U);
  // x: 64 + x / 10 * 560; y: 28 + 230 - y * 230.
  EXPECT_EQ(lines[0], "64,258 344,143 624,28 204,200.5");
}

TEST(SvgPlot, PointsMapToHandComputedPixelsOnLogAxis) {
  Panel p = line_panel({1, 10, 100, 1000}, {0, 1, 2, 3});
  p.log_x = true;  // data spans exactly decades 0..3, so the axis is [1, 1000]
  p.y_min = 0;
  p.y_max = 3;
  const auto pts = parse_points(polyline_points(render_svg(one_panel(p))).at(0));
  ASSERT_EQ(pts.size(), 4U);
  for (std::size_t i = 0; i < 4; ++i) {
    const double k = static_cast<double>(i);
    EXPECT_NEAR(pts[i].x, kLeft + k / 3.0 * kWidth, 0.05);  // one decade = 560 / 3 px
    EXPECT_NEAR(pts[i].y, kTop + kHeight - k / 3.0 * kHeight, 0.05);
  }
}

TEST(SvgPlot, PointsMapToHandComputedPixelsOnALogYAxisAndNonPositiveYIsNotDrawn) {
  // An RMS error per iteration falling three decades (the learning plot's panel).
  Panel p = line_panel({0, 1, 2, 3, 4}, {1e-6, 1e-7, 1e-8, 1e-9, 0.0});
  p.log_y = true;  // the positive data spans decades -9..-6 exactly: the axis is [1e-9, 1e-6]
  p.x_min = 0;
  p.x_max = 3;
  const std::vector<std::string> lines = polyline_points(render_svg(one_panel(p)));
  ASSERT_EQ(lines.size(), 1U);
  const auto pts = parse_points(lines[0]);
  ASSERT_EQ(pts.size(), 4U);  // y = 0 has no place on a log axis
  for (std::size_t i = 0; i < 4; ++i) {
    const double k = static_cast<double>(i);
    EXPECT_NEAR(pts[i].x, kLeft + k / 3.0 * kWidth, 0.05);
    EXPECT_NEAR(pts[i].y, kTop + k / 3.0 * kHeight, 0.05);  // one decade down = 230 / 3 px
  }
}

TEST(SvgPlot, PlotAreaMatchesLayoutConstants) {
  Figure f;
  f.panels.resize(3);
  f.columns = 2;
  const Rect a = plot_area(f, 0);
  EXPECT_DOUBLE_EQ(a.x, kLeft);
  EXPECT_DOUBLE_EQ(a.y, kTop);
  EXPECT_DOUBLE_EQ(a.width, kWidth);
  EXPECT_DOUBLE_EQ(a.height, kHeight);
  const Rect b = plot_area(f, 1);  // second column
  EXPECT_DOUBLE_EQ(b.x, 640.0 + kLeft);
  EXPECT_DOUBLE_EQ(b.y, kTop);
  const Rect c = plot_area(f, 2);  // second row, first column
  EXPECT_DOUBLE_EQ(c.x, kLeft);
  EXPECT_DOUBLE_EQ(c.y, 300.0 + kTop);
}

TEST(SvgPlot, TitleAndNotesPushPanelsDownByTheHeaderHeight) {
  Panel p = line_panel({0, 10}, {0, 1});
  p.x_min = 0;
  p.x_max = 10;
  p.y_min = 0;
  p.y_max = 1;
  Figure f = one_panel(p);
  f.title = "design";
  f.notes = {"Kp = 1", "Ki = 2"};
  const double header = layout::kTitleHeight + 2 * layout::kNoteHeight + layout::kHeaderPad;
  EXPECT_DOUBLE_EQ(header_height(f), header);  // 28 + 30 + 6 = 64
  const std::string svg = render_svg(f);
  EXPECT_EQ(polyline_points(svg).at(0), "64,322 624,92");  // 64 + 258, 64 + 28
  EXPECT_NE(svg.find("height=\"364\""), std::string::npos);
}

TEST(SvgPlot, LogAxisLabelsDecadesFromOneToHundredThousand) {
  const Axis a = log_axis(1.0, 1e5);
  EXPECT_TRUE(a.log);
  EXPECT_DOUBLE_EQ(a.lo, 1.0);
  EXPECT_DOUBLE_EQ(a.hi, 1e5);
  const std::vector<std::string> expected = {"1", "10", "100", "1k", "10k", "100k"};
  EXPECT_EQ(a.labels, expected);
  ASSERT_EQ(a.major.size(), 6U);
  EXPECT_DOUBLE_EQ(a.major[3], 1000.0);

  Panel p = line_panel({1, 1e5}, {0, 1});
  p.log_x = true;
  const std::string svg = render_svg(one_panel(p));
  for (const auto& label : expected) {
    EXPECT_NE(svg.find(">" + label + "</text>"), std::string::npos) << label;
  }
}

TEST(SvgPlot, LogAxisHasMinorGridAtTwoToNineInEveryDecade) {
  const Axis a = log_axis(1.0, 1e5);
  ASSERT_EQ(a.minor.size(), 5U * 8U);
  EXPECT_DOUBLE_EQ(a.minor[0], 2.0);
  EXPECT_DOUBLE_EQ(a.minor[7], 9.0);
  EXPECT_DOUBLE_EQ(a.minor[8], 20.0);
  EXPECT_NEAR(a.minor.back(), 9e4, 1e-9);

  Panel p = line_panel({1, 1e5}, {0, 1});
  p.log_x = true;
  p.y_min = 0;
  p.y_max = 1;
  p.y_step = 0.5;
  const std::string svg = render_svg(one_panel(p));
  EXPECT_EQ(count(svg, "class=\"mi\""), 40U);
  EXPECT_EQ(count(svg, "class=\"ma\""), 6U + 3U);  // 6 decades, y = 0, 0.5, 1
}

TEST(SvgPlot, LogAxisExtendsToWholeDecadesAroundTheData) {
  const Axis a = log_axis(3.0, 4500.0);
  EXPECT_DOUBLE_EQ(a.lo, 1.0);
  EXPECT_DOUBLE_EQ(a.hi, 1e4);
}

TEST(SvgPlot, LogAxisSkipsNonPositiveX) {
  Panel p = line_panel({-1, 0, 1, 10, 100}, {5, 5, 0, 1, 2});
  p.log_x = true;
  const std::string svg = render_svg(one_panel(p));
  const auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 1U);
  EXPECT_EQ(parse_points(lines[0]).size(), 3U);
  // The skipped points do not stretch the y range either: 0..2 gives nice ticks up to 2.
  EXPECT_EQ(svg.find(">5</text>"), std::string::npos);
}

TEST(SvgPlot, LogAxisNarrowerThanADecadeLabelsTwosAndFives) {
  const Axis a = log_axis(kNaN, kNaN, 150.0, 600.0);
  const std::vector<std::string> expected = {"200", "500"};
  EXPECT_EQ(a.labels, expected);
}

TEST(SvgPlot, NiceTicksForZeroToPointSevenThreeAreTenthsOrFifths) {
  const Axis a = linear_axis(0.0, 0.73, 4);
  ASSERT_GE(a.major.size(), 2U);
  const double step = a.major[1] - a.major[0];
  EXPECT_TRUE(std::fabs(step - 0.1) < 1e-12 || std::fabs(step - 0.2) < 1e-12) << step;
  EXPECT_DOUBLE_EQ(a.major.front(), 0.0);
  EXPECT_GE(a.hi, 0.73);
  EXPECT_LT(a.hi, 0.73 + step);
  for (std::size_t i = 0; i < a.major.size(); ++i) {
    EXPECT_NEAR(a.major[i], static_cast<double>(i) * step, 1e-12);
  }
  const std::vector<std::string> expected = {"0", "0.2", "0.4", "0.6", "0.8"};
  EXPECT_EQ(a.labels, expected);  // target 4 intervals: raw step 0.18 rounds to 0.2
}

TEST(SvgPlot, NiceTicksAreOneTwoOrFiveTimesAPowerOfTen) {
  for (const auto& [lo, hi] : std::vector<std::pair<double, double>>{
           {0, 1}, {-3.7, 12.2}, {1e-6, 7e-6}, {-180, 10}, {0.001, 0.0013}, {2e4, 9.9e5}}) {
    const Axis a = linear_axis(lo, hi, 5);
    ASSERT_GE(a.major.size(), 3U) << lo << ".." << hi;
    const double step = a.major[1] - a.major[0];
    const double mantissa = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
    EXPECT_TRUE(std::fabs(mantissa - 1) < 1e-6 || std::fabs(mantissa - 2) < 1e-6 ||
                std::fabs(mantissa - 5) < 1e-6)
        << lo << ".." << hi << " step " << step;
    EXPECT_LE(a.lo, lo);
    EXPECT_GE(a.hi, hi);
  }
}

TEST(SvgPlot, LinearTickLabelsAreCompact) {
  EXPECT_EQ(linear_axis(0.0, 1.5, 3).labels, (std::vector<std::string>{"0", "0.5", "1", "1.5"}));
  // Milliseconds on a time axis share the "m" prefix.
  EXPECT_EQ(linear_axis(0.0, 0.002, 4).labels,
            (std::vector<std::string>{"0", "0.5m", "1m", "1.5m", "2m"}));
  EXPECT_EQ(linear_axis(0.0, 20000.0, 2).labels, (std::vector<std::string>{"0", "10k", "20k"}));
  EXPECT_EQ(linear_axis(-180.0, 0.0, 4, -180.0, 0.0, 45.0).labels,
            (std::vector<std::string>{"-180", "-135", "-90", "-45", "0"}));
}

TEST(SvgPlot, FormatNumberUsesSiSuffixOutsideHundredthsToThousands) {
  EXPECT_EQ(format_number(0.0), "0");
  EXPECT_EQ(format_number(0.5), "0.5");
  EXPECT_EQ(format_number(-12.5), "-12.5");
  EXPECT_EQ(format_number(999.0), "999");
  EXPECT_EQ(format_number(1000.0), "1k");
  EXPECT_EQ(format_number(2.5e6), "2.5M");
  EXPECT_EQ(format_number(1e6), "1M");
  EXPECT_EQ(format_number(0.001), "1m");
  EXPECT_EQ(format_number(2e-5), "20\xC2\xB5");
  EXPECT_EQ(format_number(1e-18), "1e-18");
}

TEST(SvgPlot, FixedYRangeKeepsItsEnds) {
  const Axis a = linear_axis(-500.0, 500.0, 4, -60.0, 20.0);
  EXPECT_DOUBLE_EQ(a.lo, -60.0);
  EXPECT_DOUBLE_EQ(a.hi, 20.0);
  EXPECT_DOUBLE_EQ(a.major.front(), -60.0);
  EXPECT_DOUBLE_EQ(a.major.back(), 20.0);
}

TEST(SvgPlot, EmptyAndConstantDataGetAFiniteNonEmptyRange) {
  const Axis none = linear_axis(kNaN, kNaN, 4);
  EXPECT_DOUBLE_EQ(none.lo, 0.0);
  EXPECT_DOUBLE_EQ(none.hi, 1.0);
  const Axis zero = linear_axis(0.0, 0.0, 4);
  EXPECT_LT(zero.lo, 0.0);
  EXPECT_GT(zero.hi, 0.0);
  const Axis flat = linear_axis(3.0, 3.0, 4);
  EXPECT_LT(flat.lo, 3.0);
  EXPECT_GT(flat.hi, 3.0);
  const Axis decade = log_axis(10.0, 10.0);
  EXPECT_DOUBLE_EQ(decade.lo, 10.0);
  EXPECT_DOUBLE_EQ(decade.hi, 100.0);

  Figure f;
  f.panels.push_back(line_panel({1, 2, 3}, {7, 7, 7}));
  f.panels.push_back(Panel{});                     // no series at all
  f.panels.push_back(line_panel({}, {}));          // empty series
  f.panels.push_back(line_panel({kNaN}, {kNaN}));  // nothing finite
  f.panels.back().log_x = true;
  const std::string svg = render_svg(f);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  EXPECT_EQ(polyline_points(svg).size(), 1U);  // the flat line
  const auto flat_line = parse_points(polyline_points(svg)[0]);
  ASSERT_EQ(flat_line.size(), 3U);
  EXPECT_NEAR(flat_line[0].y, kTop + kHeight / 2.0, 0.05);  // 7 sits mid-range
}

TEST(SvgPlot, SeriesIsClippedToThePlotArea) {
  Panel p = line_panel({0, 1, 2, 3, 4}, {0, 10, 0, 1e300, 0});
  p.y_min = -1;
  p.y_max = 1;
  const std::string svg = render_svg(one_panel(p));
  EXPECT_NE(svg.find("<clipPath id=\"nl-clip-0\"><rect x=\"64\" y=\"28\" width=\"560\" "
                     "height=\"230\"/></clipPath>"),
            std::string::npos);
  EXPECT_NE(svg.find("<g clip-path=\"url(#nl-clip-0)\">"), std::string::npos);
  // Geometry is cut just outside the frame too, so no coordinate runs away (1e300 stays small).
  const auto lines = polyline_points(svg);
  EXPECT_GE(lines.size(), 2U);
  for (const auto& line : lines) {
    for (const XY& pt : parse_points(line)) {
      EXPECT_GE(pt.y, kTop - 2.0 - 0.05);
      EXPECT_LE(pt.y, kTop + kHeight + 2.0 + 0.05);
    }
  }
  EXPECT_LT(svg.size(), 8000U);
}

TEST(SvgPlot, ReferenceLinesAndMarkersAreDrawnWithTheirLabels) {
  Panel p = line_panel({1, 10, 100, 1000}, {40, 20, 0, -20});
  p.log_x = true;
  p.vlines.push_back({100.0, "fc = 100 Hz"});
  p.hlines.push_back({-3.0, "-3 dB", false});
  p.markers.push_back({100.0, 0.0, "crossover"});
  const std::string svg = render_svg(one_panel(p));
  EXPECT_NE(svg.find(">fc = 100 Hz</text>"), std::string::npos);
  EXPECT_NE(svg.find(">-3 dB</text>"), std::string::npos);
  EXPECT_NE(svg.find(">crossover</text>"), std::string::npos);
  // The vline at 100 Hz, two decades into 1..1000: x = 64 + 2/3 * 560 = 437.3.
  EXPECT_NE(svg.find("<line x1=\"437.3\" y1=\"28\" x2=\"437.3\" y2=\"258\""), std::string::npos);
  EXPECT_NE(svg.find("<circle cx=\"437.3\""), std::string::npos);
  EXPECT_EQ(count(svg, "stroke-dasharray=\"4 3\""), 1U);  // the vline; the hline is solid
}

TEST(SvgPlot, LegendListsLabelledSeriesWithTheirColours) {
  Panel p;
  p.series.push_back({"open loop", {0, 1}, {0, 1}});
  p.series.push_back({"closed loop", {0, 1}, {1, 0}, "#123456", true});
  p.series.push_back({"", {0, 1}, {0.5, 0.5}});  // unlabelled: not in the legend
  const std::string svg = render_svg(one_panel(p));
  EXPECT_EQ(count(svg, "<g class=\"legend\">"), 1U);
  EXPECT_NE(svg.find(">open loop</text>"), std::string::npos);
  EXPECT_NE(svg.find(">closed loop</text>"), std::string::npos);
  EXPECT_EQ(count(svg, "stroke=\"#1f77b4\""), 2U);  // palette colour 0: line + legend sample
  EXPECT_EQ(count(svg, "stroke=\"#123456\""), 2U);
  EXPECT_EQ(count(svg, "stroke=\"#2ca02c\""), 1U);  // palette colour 2: line only

  p.legend = LegendPlace::kNone;
  EXPECT_EQ(render_svg(one_panel(p)).find("class=\"legend\""), std::string::npos);
}

TEST(SvgPlot, TextIsXmlEscaped) {
  EXPECT_EQ(xml_escape("a<b & \"c\" > 'd'"), "a&lt;b &amp; &quot;c&quot; &gt; &apos;d&apos;");
  EXPECT_EQ(xml_escape(std::string("bell\x07!")), "bell!");

  Panel p = line_panel({0, 1}, {0, 1});
  p.title = "|S| <= 6 dB & \"robust\"";
  p.series[0].label = "C<s>";
  p.series[0].color = "red\" onload=\"x";
  p.x_label = "w [rad/s]";
  Figure f = one_panel(p);
  f.title = "R&D";
  f.notes = {"Ms < 2"};
  const std::string svg = render_svg(f);
  EXPECT_NE(svg.find("|S| &lt;= 6 dB &amp; &quot;robust&quot;"), std::string::npos);
  EXPECT_NE(svg.find(">C&lt;s&gt;</text>"), std::string::npos);
  EXPECT_NE(svg.find(">R&amp;D</text>"), std::string::npos);
  EXPECT_NE(svg.find(">Ms &lt; 2</text>"), std::string::npos);
  EXPECT_EQ(svg.find("onload=\""), std::string::npos);
  EXPECT_EQ(svg.find("R&D"), std::string::npos);
}

TEST(SvgPlot, FiveThousandPointSeriesStaysSmallAndKeepsItsExtremes) {
  constexpr int kN = 5000;
  std::vector<double> t(kN), y(kN);
  for (int i = 0; i < kN; ++i) {
    t[static_cast<std::size_t>(i)] = i * 1e-4;
    y[static_cast<std::size_t>(i)] = std::sin(2.0 * std::numbers::pi * 50.0 * i * 1e-4);
  }
  y[2500] = 3.0;  // a one-sample spike must survive decimation
  Panel p = line_panel(t, y);
  p.y_min = -4;
  p.y_max = 4;
  const std::string svg = render_svg(one_panel(p));
  EXPECT_LT(svg.size(), 64U * 1024U);
  const auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 1U);
  const auto pts = parse_points(lines[0]);
  EXPECT_LT(pts.size(), 4U * 561U);  // at most first/min/max/last per pixel column
  double top = 1e9;
  for (const XY& pt : pts) top = std::min(top, pt.y);
  EXPECT_NEAR(top, kTop + kHeight - (3.0 + 4.0) / 8.0 * kHeight, 0.05);  // y = 3 at 229.25 px
}

TEST(SvgPlot, MismatchedXAndYThrowNamingTheSeries) {
  Panel p = line_panel({0, 1, 2}, {0, 1});
  p.series[0].label = "step response";
  try {
    (void)render_svg(one_panel(p));
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("step response"), std::string::npos) << e.what();
  }
}

TEST(SvgPlot, BadRangesAndSizesThrow) {
  Panel p = line_panel({1, 2}, {0, 1});
  p.y_min = 1;
  p.y_max = 1;
  EXPECT_THROW((void)render_svg(one_panel(p)), std::invalid_argument);
  p = line_panel({1, 2}, {0, 1});
  p.log_x = true;
  p.x_min = 0;
  EXPECT_THROW((void)render_svg(one_panel(p)), std::invalid_argument);
  p = line_panel({1, 2}, {0, 1});
  p.y_step = -1;
  EXPECT_THROW((void)render_svg(one_panel(p)), std::invalid_argument);
  Figure f = one_panel(line_panel({1, 2}, {0, 1}));
  f.columns = 0;
  EXPECT_THROW((void)render_svg(f), std::invalid_argument);
  f.columns = 1;
  f.panel_height = 50;
  EXPECT_THROW((void)render_svg(f), std::invalid_argument);
}

TEST(SvgPlot, WriteSvgToMissingDirectoryThrowsNamingThePath) {
  const std::string path = "/nonexistent-nanoloop-dir/sub/bode.svg";
  try {
    write_svg(one_panel(line_panel({0, 1}, {0, 1})), path);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find("No such file or directory"), std::string::npos) << what;
  }
}

TEST(SvgPlot, WriteSvgWritesTheRenderedDocument) {
  const Figure f = one_panel(line_panel({0, 1, 2}, {2, 1, 0}));
  const std::string path = testing::TempDir() + "nanoloop_test_svg_plot.svg";
  write_svg(f, path);
  std::ifstream in(path, std::ios::binary);
  std::stringstream content;
  content << in.rdbuf();
  EXPECT_EQ(content.str(), render_svg(f));
  std::remove(path.c_str());
}

}  // namespace
}  // namespace nanoloop::daemon
