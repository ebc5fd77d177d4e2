#pragma once
// Dependency-free SVG plots for engineering figures: Bode magnitude/phase, step responses,
// sensitivity curves. One Figure is a grid of Panels; each Panel has its own axes, series,
// reference lines and markers. Design-time code: allocates freely, throws on bad input.
//
// Output is deterministic (same Figure -> same bytes) and small: coordinates are printed in
// pixels with one decimal, and points that share a pixel column are reduced to the first, the
// lowest, the highest and the last of them, which draws the same picture at 1 px resolution.

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/daemon/security/xml_escape.hpp"

namespace nanoloop::daemon {

struct Series {
  std::string label;  ///< legend text; an empty label keeps the series out of the legend
  std::vector<double> x, y;
  std::string color = "";  ///< any SVG colour; empty picks palette colour (index in the panel)
  bool dashed = false;
};

/// A dot with a text label, e.g. the crossover point or the peak of a sensitivity curve.
struct Marker {
  double x, y;
  std::string label;
  std::string color = "";  ///< empty: dark grey
};

/// Vertical reference line across the plot area (crossover frequency, phase-margin frequency).
struct VLine {
  double x;
  std::string label;
  bool dashed = true;
  std::string color = "";  ///< empty: grey
};

/// Horizontal reference line across the plot area (-3 dB, gain margin, -180 deg).
struct HLine {
  double y;
  std::string label;
  bool dashed = true;
  std::string color = "";  ///< empty: grey
};

/// Where a panel's legend goes. kAuto: the first corner (top right, top left, bottom right,
/// bottom left) where it covers no data; with none free, the y axis gets headroom at the top
/// (a fixed y_max cannot: use kRight there). kRight: beside the plot area, which narrows by
/// the legend's width: never on the data.
enum class LegendPlace { kTopRight, kTopLeft, kBottomRight, kBottomLeft, kNone, kAuto, kRight };

struct Panel {
  std::string title, x_label, y_label;
  bool log_x = false;
  bool log_y = false;  ///< decades on y (values <= 0 are not drawn); y_step does not apply
  std::optional<double> x_min, x_max;  ///< otherwise from the data (decades on a log axis)
  std::optional<double> y_min, y_max;  ///< otherwise autoscale with nice round ticks
  std::optional<double> y_step;        ///< fixed linear y tick spacing (e.g. 45 for phase)
  bool y_plain = false;  ///< y tick labels as plain numbers (degrees: -540, not -0.54k)
  std::vector<Series> series;
  std::vector<Marker> markers;
  std::vector<VLine> vlines;
  std::vector<HLine> hlines;
  LegendPlace legend = LegendPlace::kTopRight;
};

struct Figure {
  std::string title;
  std::vector<Panel> panels;
  int columns = 1;                            ///< panels fill rows left to right
  int panel_width = 640, panel_height = 300;  ///< pixels, including the panel's margins
  std::vector<std::string> notes;  ///< text lines under the title (monospace), e.g. a summary
};

/// Complete standalone SVG document (UTF-8, no XML declaration, starts with "<svg").
/// Throws std::invalid_argument naming the panel/series for: x and y of different lengths,
/// columns < 1, a panel too small to hold its margins, min >= max in an explicit range, an
/// explicit log range that is not positive, a y_step that is not positive.
[[nodiscard]] std::string render_svg(const Figure& figure);

/// Writes render_svg(figure) to path. Throws std::runtime_error naming the path and the system's
/// reason (errno text) if the file cannot be opened or written.
void write_svg(const Figure& figure, const std::string& path);

// ---- Building blocks, public so that tests and callers can reason about the pixels ----------

/// Layout in pixels. The figure header holds the title and notes; every panel is a
/// panel_width x panel_height cell under it, and its plot area is the cell minus the margins.
namespace layout {
inline constexpr double kTitleHeight = 28.0;  ///< figure title line (only if a title is set)
inline constexpr double kNoteHeight = 15.0;   ///< one per note line
inline constexpr double kHeaderPad = 6.0;     ///< below title/notes (only if either is present)
inline constexpr double kMarginLeft = 64.0;   ///< y tick labels and y axis label
inline constexpr double kMarginRight = 16.0;
inline constexpr double kMarginTop = 28.0;     ///< panel title
inline constexpr double kMarginBottom = 42.0;  ///< x tick labels and x axis label
inline constexpr double kLegendGap = 8.0;      ///< between the plot area and a kRight legend
// Fonts (the stylesheet's sizes) and the text box estimate every label is placed by, so that
// labels of a panel never overlap: kCharEm of the font size per character, kAscentEm above the
// baseline, kDescentEm below (generous for sans-serif digits and lower case).
inline constexpr double kTextFontPx = 11.0;  ///< axis labels, legend
inline constexpr double kTickFontPx = 10.0;
inline constexpr double kLabelFontPx = 10.0;  ///< reference-line and marker labels
inline constexpr double kTitleFontPx = 12.0;  ///< panel title (bold)
inline constexpr double kCharEm = 0.62;
inline constexpr double kAscentEm = 0.8;
inline constexpr double kDescentEm = 0.25;
}  // namespace layout

struct Rect {
  double x = 0.0, y = 0.0, width = 0.0, height = 0.0;
};

/// Height of the figure header: kTitleHeight if titled, kNoteHeight per note, kHeaderPad if
/// either; 0 for a figure without title and notes.
[[nodiscard]] double header_height(const Figure& figure);
/// The plot area (inside the frame) of panel `index`, in document pixels (narrower by its
/// legend with LegendPlace::kRight).
[[nodiscard]] Rect plot_area(const Figure& figure, std::size_t index);

/// One axis: its range in data units, where the ticks go and what they say.
struct Axis {
  double lo = 0.0, hi = 1.0;  ///< data units (not log10) even on a log axis
  bool log = false;
  std::vector<double> major;        ///< grid line and tick, data units
  std::vector<std::string> labels;  ///< one per major tick; empty string = unlabelled tick
  std::vector<double> minor;        ///< lighter grid lines (2..9 per decade on a log axis)
};

/// Linear axis over [data_lo, data_hi] with about target_count intervals of 1, 2 or 5 x 10^k.
/// An end given in fixed_lo / fixed_hi is kept as is; a free end is extended to the next tick.
/// step > 0 forces the tick spacing. An empty (NaN) or zero-width data range gets a sensible
/// default ([0, 1], or +-10 % around a single value, +-1 around zero).
[[nodiscard]] Axis linear_axis(double data_lo, double data_hi, int target_count,
                               std::optional<double> fixed_lo = {},
                               std::optional<double> fixed_hi = {}, double step = 0.0);
/// Log axis: free ends go out to whole decades; majors at decades (10^k), minors at 2..9 x 10^k.
/// data_lo/data_hi must be > 0 or NaN (no data: 1..10).
[[nodiscard]] Axis log_axis(double data_lo, double data_hi, std::optional<double> fixed_lo = {},
                            std::optional<double> fixed_hi = {});

/// Compact number: 0.5, 1, 1.5, 250 plain; outside [0.01, 1000) with an SI suffix (1k, 10k, 2.5M,
/// 1m, 20µ), e-notation beyond femto/tera.
[[nodiscard]] std::string format_number(double v);

/// The plots' text goes through the one XML escape (security/xml_escape.hpp).
using security::xml_escape;

}  // namespace nanoloop::daemon
