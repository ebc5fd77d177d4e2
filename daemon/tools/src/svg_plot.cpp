#include "nanoloop/daemon/svg_plot.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <iterator>
#include <limits>
#include <stdexcept>
#include <string_view>
#include <system_error>
#include <utility>

namespace nanoloop::daemon {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Tolerance for "is this value on a tick": ticks are k * step, computed in double.
constexpr double kTickEps = 1e-9;
// Pixel coordinates are clamped here before clipping so differences cannot overflow; a point
// this far off the plot is off by less than the printed precision where the line is visible.
constexpr double kPixelLimit = 1e15;
// Clipping rectangle is the plot area grown by this much, so line joins at the frame are not
// cut square by the geometry (the clipPath still cuts at the frame).
constexpr double kClipGrow = 2.0;
constexpr int kMaxTicks = 1000;

// Tableau 10: distinguishable, print-safe, colour-blind tolerable for the first few.
constexpr std::array<std::string_view, 10> kPalette = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e",
                                                       "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                                                       "#bcbd22", "#17becf"};
constexpr std::string_view kRefColor = "#666666";
constexpr std::string_view kMarkerColor = "#222222";

template <typename... Args>
void put(std::string& out, fmt::format_string<Args...> f, Args&&... args) {
  fmt::format_to(std::back_inserter(out), f, std::forward<Args>(args)...);
}

void strip_zeros(std::string& s) {
  if (s.find('.') == std::string::npos) return;
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
}

std::string fixed(double v, int decimals) {
  std::string s = fmt::format("{:.{}f}", v, decimals);
  strip_zeros(s);
  if (s == "-0") s = "0";
  return s;
}

// Pixel coordinate: one decimal, no trailing ".0", never "-0".
std::string px(double v) {
  double r = std::round(v * 10.0) / 10.0;
  if (r == 0.0) r = 0.0;
  return fixed(r, 1);
}

// v with `sig` significant digits in fixed notation, trailing zeros removed.
std::string significant(double v, int sig) {
  if (v == 0.0) return "0";
  const int mag = static_cast<int>(std::floor(std::log10(std::fabs(v))));
  return fixed(v, std::clamp(sig - 1 - mag, 0, 20));
}

std::string_view si_prefix(int e3) {
  // e3 in [-15, 12], multiple of 3.
  static constexpr std::array<std::string_view, 10> kPrefix = {"f", "p", "n", "\xC2\xB5", "m",
                                                               "",  "k", "M", "G",        "T"};
  return kPrefix[static_cast<std::size_t>(e3 / 3 + 5)];
}

int engineering_exponent(double a) { return static_cast<int>(std::floor(std::log10(a) / 3.0)) * 3; }

bool in_si_range(int e3) { return e3 >= -15 && e3 <= 12; }

// Smallest number of decimals that prints `step` exactly (up to 15), so that neighbouring tick
// labels differ even on an axis with a large offset (1M, 1.0000005M, ...).
int decimals_for(double step) {
  int d = 0;
  double s = std::fabs(step);
  while (d < 15 && std::fabs(s - std::round(s)) > 1e-6 * s) {
    s *= 10.0;
    ++d;
  }
  return d;
}

// Heckbert's "nice number", rounding: 1, 2, 5 or 10 times a power of ten.
double nice_step(double raw) {
  const double e = std::floor(std::log10(raw));
  const double f = raw / std::pow(10.0, e);
  const double nf = f < 1.5 ? 1.0 : f < 3.0 ? 2.0 : f < 7.0 ? 5.0 : 10.0;
  return nf * std::pow(10.0, e);
}

// Labels for ticks on a linear axis share one SI prefix and one number of decimals, so they
// line up and read as a scale: 0, 0.5m, 1m, 1.5m rather than 0, 0.0005, 0.001, 0.0015.
std::vector<std::string> linear_labels(const std::vector<double>& ticks, double step) {
  double max_abs = 0.0;
  for (double t : ticks) max_abs = std::max(max_abs, std::fabs(t));
  int e3 = 0;
  if (max_abs > 0.0 && (max_abs < 0.01 || max_abs >= 1000.0)) e3 = engineering_exponent(max_abs);
  std::vector<std::string> labels;
  labels.reserve(ticks.size());
  if (!in_si_range(e3)) {
    for (double t : ticks) labels.push_back(format_number(t));
    return labels;
  }
  const double scale = std::pow(10.0, e3);
  const int decimals = decimals_for(step / scale);
  for (double t : ticks) {
    std::string s = fixed(t / scale, decimals);
    if (s != "0") s += si_prefix(e3);
    labels.push_back(std::move(s));
  }
  return labels;
}

double degenerate_half_width(double v) { return v == 0.0 ? 1.0 : 0.1 * std::fabs(v); }

// ---- geometry --------------------------------------------------------------------------------

struct Pt {
  double x, y;
};

// Liang-Barsky: clips segment a-b to rect r; false if nothing is left. t0/t1 are the kept part.
bool clip_segment(const Rect& r, Pt a, Pt b, double& t0, double& t1) {
  t0 = 0.0;
  t1 = 1.0;
  const double dx = b.x - a.x, dy = b.y - a.y;
  const std::array<double, 4> p = {-dx, dx, -dy, dy};
  const std::array<double, 4> q = {a.x - r.x, r.x + r.width - a.x, a.y - r.y, r.y + r.height - a.y};
  for (std::size_t i = 0; i < 4; ++i) {
    if (p[i] == 0.0) {
      if (q[i] < 0.0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0.0) {
      if (t > t1) return false;
      t0 = std::max(t0, t);
    } else {
      if (t < t0) return false;
      t1 = std::min(t1, t);
    }
  }
  return true;
}

Pt lerp(Pt a, Pt b, double t) { return {a.x + t * (b.x - a.x), a.y + t * (b.y - a.y)}; }

bool inside(const Rect& r, Pt p) {
  return p.x >= r.x && p.x <= r.x + r.width && p.y >= r.y && p.y <= r.y + r.height;
}

// Splits one finite run into the pieces that lie inside r.
std::vector<std::vector<Pt>> clip_run(const Rect& r, const std::vector<Pt>& run) {
  std::vector<std::vector<Pt>> pieces;
  std::vector<Pt> cur;
  auto flush = [&] {
    if (!cur.empty()) pieces.push_back(std::move(cur));
    cur.clear();
  };
  for (std::size_t i = 0; i + 1 < run.size(); ++i) {
    double t0 = 0.0, t1 = 1.0;
    if (!clip_segment(r, run[i], run[i + 1], t0, t1)) {
      flush();
      continue;
    }
    if (t0 > 0.0 || cur.empty()) {
      flush();
      cur.push_back(lerp(run[i], run[i + 1], t0));
    }
    cur.push_back(t1 < 1.0 ? lerp(run[i], run[i + 1], t1) : run[i + 1]);
    if (t1 < 1.0) flush();
  }
  flush();
  return pieces;
}

// Keeps, of every stretch of consecutive points in one pixel column, the first, the lowest, the
// highest and the last (in their original order): the drawn line covers the same pixels.
std::vector<Pt> decimate_columns(const std::vector<Pt>& pts) {
  if (pts.size() <= 4) return pts;
  std::vector<Pt> out;
  out.reserve(pts.size());
  std::size_t i = 0;
  while (i < pts.size()) {
    const double col = std::floor(pts[i].x);
    std::size_t j = i, lo = i, hi = i;
    while (j < pts.size() && std::floor(pts[j].x) == col) {
      if (pts[j].y < pts[lo].y) lo = j;
      if (pts[j].y > pts[hi].y) hi = j;
      ++j;
    }
    std::array<std::size_t, 4> keep = {i, lo, hi, j - 1};
    std::sort(keep.begin(), keep.end());
    for (std::size_t k = 0; k < keep.size(); ++k) {
      if (k == 0 || keep[k] != keep[k - 1]) out.push_back(pts[keep[k]]);
    }
    i = j;
  }
  return out;
}

std::string points_attr(const std::vector<Pt>& pts) {
  std::string s;
  s.reserve(pts.size() * 12);
  std::int64_t last_x = std::numeric_limits<std::int64_t>::min(), last_y = last_x;
  for (const Pt& p : pts) {
    const auto qx = static_cast<std::int64_t>(std::llround(p.x * 10.0));
    const auto qy = static_cast<std::int64_t>(std::llround(p.y * 10.0));
    if (qx == last_x && qy == last_y) continue;  // same printed point
    last_x = qx;
    last_y = qy;
    if (!s.empty()) s += ' ';
    s += px(p.x);
    s += ',';
    s += px(p.y);
  }
  return s;
}

// ---- panels ----------------------------------------------------------------------------------

struct View {
  Rect r;
  Axis x, y;
  double tx_lo, tx_hi, ty_lo, ty_hi;

  View(Rect area, Axis xa, Axis ya) : r(area), x(std::move(xa)), y(std::move(ya)) {
    tx_lo = x.log ? std::log10(x.lo) : x.lo;
    tx_hi = x.log ? std::log10(x.hi) : x.hi;
    ty_lo = y.log ? std::log10(y.lo) : y.lo;
    ty_hi = y.log ? std::log10(y.hi) : y.hi;
  }
  [[nodiscard]] bool x_valid(double v) const { return std::isfinite(v) && (!x.log || v > 0.0); }
  // NaN for a value the axis cannot show (non-finite, or <= 0 on a log axis).
  [[nodiscard]] double map_x(double v) const {
    if (!x_valid(v)) return kNaN;
    const double t = x.log ? std::log10(v) : v;
    return std::clamp(r.x + (t - tx_lo) / (tx_hi - tx_lo) * r.width, -kPixelLimit, kPixelLimit);
  }
  [[nodiscard]] double map_y(double v) const {
    if (!std::isfinite(v) || (y.log && v <= 0.0)) return kNaN;
    const double t = y.log ? std::log10(v) : v;
    return std::clamp(r.y + r.height - (t - ty_lo) / (ty_hi - ty_lo) * r.height, -kPixelLimit,
                      kPixelLimit);
  }
  [[nodiscard]] bool x_in_range(double v) const {
    return x_valid(v) && v >= x.lo * (1 - kTickEps) - kTickEps &&
           v <= x.hi * (1 + kTickEps) + kTickEps;
  }
};

// Colours go into attributes and inline styles: keep what CSS colour syntax needs ("#1f77b4",
// "rgb(10%, 20%, 30%)", "steelblue") and nothing that could end the attribute or the declaration.
std::string color_of(const std::string& given, std::string_view fallback) {
  std::string out;
  for (char c : given.empty() ? std::string(fallback) : given) {
    const bool ok = (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                    c == '#' || c == '(' || c == ')' || c == ',' || c == '.' || c == '%' ||
                    c == ' ' || c == '-';
    if (ok) out += c;
  }
  return out.empty() ? std::string(fallback) : out;
}

std::string series_color(const Series& s, std::size_t index) {
  return color_of(s.color, kPalette[index % kPalette.size()]);
}

double text_width(const std::string& text, double char_px) {
  std::size_t chars = 0;
  for (char c : text) {
    chars += (static_cast<unsigned char>(c) & 0xC0U) != 0x80U ? 1U : 0U;  // UTF-8 code points
  }
  return static_cast<double>(chars) * char_px;
}

std::string panel_name(const Panel& p, std::size_t index) {
  return p.title.empty() ? fmt::format("panel {}", index) : fmt::format("panel '{}'", p.title);
}

void check_range(const Panel& p, std::size_t index, const char* axis,
                 const std::optional<double>& lo, const std::optional<double>& hi, bool log) {
  for (const auto* v : {&lo, &hi}) {
    if (v->has_value() && (!std::isfinite(**v) || (log && **v <= 0.0))) {
      throw std::invalid_argument(fmt::format(
          "svg_plot: {} has {} {}_{} = {}", panel_name(p, index),
          log ? "a log axis with" : "a non-finite", axis, v == &lo ? "min" : "max", **v));
    }
  }
  if (lo && hi && !(*lo < *hi)) {
    throw std::invalid_argument(fmt::format("svg_plot: {} has {}_min = {} not below {}_max = {}",
                                            panel_name(p, index), axis, *lo, axis, *hi));
  }
}

struct Extent {
  double lo = kNaN, hi = kNaN;
  void add(double v) {
    if (!std::isfinite(v)) return;
    lo = std::isnan(lo) ? v : std::min(lo, v);
    hi = std::isnan(hi) ? v : std::max(hi, v);
  }
};

// y_top_at_least: extend the top of a free y axis to at least this (legend headroom).
View make_view(const Panel& p, Rect area, std::optional<double> y_top_at_least = {}) {
  auto x_ok = [&](double v) { return std::isfinite(v) && (!p.log_x || v > 0.0); };
  Extent ex;
  for (const Series& s : p.series) {
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (x_ok(s.x[i]) && std::isfinite(s.y[i])) ex.add(s.x[i]);
    }
  }
  for (const VLine& v : p.vlines) {
    if (x_ok(v.x)) ex.add(v.x);
  }
  for (const Marker& m : p.markers) {
    if (x_ok(m.x) && std::isfinite(m.y)) ex.add(m.x);
  }
  const int x_target = std::clamp(static_cast<int>(area.width / 100.0), 2, 10);
  Axis xa = p.log_x ? log_axis(ex.lo, ex.hi, p.x_min, p.x_max)
                    : linear_axis(ex.lo, ex.hi, x_target, p.x_min, p.x_max);

  // y autoscale looks only at what is visible on the x range chosen above.
  const View probe(area, xa, Axis{});
  Extent ey;
  for (const Series& s : p.series) {
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (probe.x_in_range(s.x[i]) && (!p.log_y || s.y[i] > 0.0)) ey.add(s.y[i]);
    }
  }
  for (const HLine& h : p.hlines) ey.add(h.y);
  for (const Marker& m : p.markers) {
    if (probe.x_in_range(m.x)) ey.add(m.y);
  }
  if (y_top_at_least && !p.y_max) ey.add(*y_top_at_least);
  const int y_target = std::clamp(static_cast<int>(area.height / 40.0), 2, 10);
  Axis ya = p.log_y ? log_axis(ey.lo, ey.hi, p.y_min, p.y_max)
                    : linear_axis(ey.lo, ey.hi, y_target, p.y_min, p.y_max, p.y_step.value_or(0.0));
  if (p.y_plain)
    for (std::size_t i = 0; i < ya.major.size(); ++i)
      ya.labels[i] = fmt::format("{:.10g}", ya.major[i]);
  return View(area, std::move(xa), std::move(ya));
}

void render_grid(std::string& out, const View& v) {
  const Rect& r = v.r;
  out += "<g class=\"grid\">\n";
  auto vertical = [&](double x, const char* cls) {
    const std::string xs = px(v.map_x(x));
    put(out, "<line class=\"{}\" x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\"/>\n", cls, xs, px(r.y), xs,
        px(r.y + r.height));
  };
  auto horizontal = [&](double y, const char* cls) {
    const std::string ys = px(v.map_y(y));
    put(out, "<line class=\"{}\" x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\"/>\n", cls, px(r.x), ys,
        px(r.x + r.width), ys);
  };
  for (double x : v.x.minor) vertical(x, "mi");
  for (double y : v.y.minor) horizontal(y, "mi");
  for (double x : v.x.major) vertical(x, "ma");
  for (double y : v.y.major) horizontal(y, "ma");
  out += "</g>\n";
}

// ---- text placement --------------------------------------------------------------------------
// Every label of a panel is a box (estimated from the font size: layout::kCharEm wide per
// character, kAscentEm above the baseline, kDescentEm below); a label that could land on
// another (reference-line and marker labels) tries its candidate places in order and takes the
// first that covers no box placed before it.
enum class Anchor { kStart, kMiddle, kEnd };

const char* anchor_name(Anchor a) {
  return a == Anchor::kStart ? "start" : a == Anchor::kMiddle ? "middle" : "end";
}

Rect text_box(const std::string& text, double x, double baseline, Anchor a, double font_px) {
  const double w = text_width(text, layout::kCharEm * font_px);
  const double x0 = a == Anchor::kStart ? x : a == Anchor::kMiddle ? x - w / 2.0 : x - w;
  return {x0, baseline - layout::kAscentEm * font_px, w,
          (layout::kAscentEm + layout::kDescentEm) * font_px};
}

bool overlap(const Rect& a, const Rect& b) {
  return a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height;
}

struct Candidate {
  double x, y;
  Anchor anchor;
};

class Placer {
 public:
  explicit Placer(Rect bounds) : bounds_(bounds) {}
  void occupy(const Rect& b) { boxes_.push_back(b); }
  /// The first candidate whose box is inside the bounds and covers no placed box; if none is,
  /// the one that covers the fewest. Occupies its box.
  Candidate place(const std::string& text, double font_px, const std::vector<Candidate>& cs) {
    std::size_t best = 0, best_hits = std::numeric_limits<std::size_t>::max();
    for (std::size_t i = 0; i < cs.size(); ++i) {
      const Rect b = text_box(text, cs[i].x, cs[i].y, cs[i].anchor, font_px);
      std::size_t hits = inside_bounds(b) ? 0U : 1000U;
      for (const Rect& o : boxes_) hits += overlap(b, o) ? 1U : 0U;
      if (hits < best_hits) {
        best = i;
        best_hits = hits;
      }
      if (hits == 0) break;
    }
    occupy(text_box(text, cs[best].x, cs[best].y, cs[best].anchor, font_px));
    return cs[best];
  }

 private:
  [[nodiscard]] bool inside_bounds(const Rect& b) const {
    return b.x >= bounds_.x && b.y >= bounds_.y && b.x + b.width <= bounds_.x + bounds_.width &&
           b.y + b.height <= bounds_.y + bounds_.height;
  }
  Rect bounds_;
  std::vector<Rect> boxes_;
};

void render_tick_labels(std::string& out, const View& v, Placer& placer) {
  const Rect& r = v.r;
  out += "<g class=\"tl\">\n";
  for (std::size_t i = 0; i < v.x.major.size(); ++i) {
    if (v.x.labels[i].empty()) continue;
    const double x = v.map_x(v.x.major[i]), y = r.y + r.height + 14.0;
    placer.occupy(text_box(v.x.labels[i], x, y, Anchor::kMiddle, layout::kTickFontPx));
    put(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n", px(x), px(y),
        xml_escape(v.x.labels[i]));
  }
  for (std::size_t i = 0; i < v.y.major.size(); ++i) {
    if (v.y.labels[i].empty()) continue;
    const double x = r.x - 5.0, y = v.map_y(v.y.major[i]) + 3.5;
    placer.occupy(text_box(v.y.labels[i], x, y, Anchor::kEnd, layout::kTickFontPx));
    put(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>\n", px(x), px(y),
        xml_escape(v.y.labels[i]));
  }
  out += "</g>\n";
}

void render_series(std::string& out, const View& v, const Series& s, std::size_t index,
                   const Rect& clip) {
  const std::string color = series_color(s, index);
  const char* dash = s.dashed ? " stroke-dasharray=\"6 3\"" : "";
  std::vector<Pt> run;
  auto flush = [&] {
    if (run.size() == 1) {
      // An isolated finite point between gaps would be an invisible zero-length line.
      if (inside(clip, run[0])) {
        put(out, "<circle cx=\"{}\" cy=\"{}\" r=\"1.5\" fill=\"{}\"/>\n", px(run[0].x),
            px(run[0].y), color);
      }
    } else if (run.size() > 1) {
      for (const auto& piece : clip_run(clip, run)) {
        const std::string points = points_attr(decimate_columns(piece));
        if (points.find(' ') == std::string::npos) continue;  // grazes the clip edge: one point
        put(out, "<polyline class=\"s\" stroke=\"{}\"{} points=\"{}\"/>\n", color, dash, points);
      }
    }
    run.clear();
  };
  for (std::size_t i = 0; i < s.x.size(); ++i) {
    const Pt p{v.map_x(s.x[i]), v.map_y(s.y[i])};
    if (std::isnan(p.x) || std::isnan(p.y)) {
      flush();
    } else {
      run.push_back(p);
    }
  }
  flush();
}

void render_ref_lines(std::string& out, const Panel& p, const View& v) {
  const Rect& r = v.r;
  for (const HLine& h : p.hlines) {
    const double y = v.map_y(h.y);
    if (std::isnan(y) || y < r.y || y > r.y + r.height) continue;
    put(out, "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\"{}/>\n", px(r.x), px(y),
        px(r.x + r.width), px(y), color_of(h.color, kRefColor),
        h.dashed ? " stroke-dasharray=\"4 3\"" : "");
  }
  for (const VLine& l : p.vlines) {
    const double x = v.map_x(l.x);
    if (std::isnan(x) || x < r.x || x > r.x + r.width) continue;
    put(out, "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\"{}/>\n", px(x), px(r.y),
        px(x), px(r.y + r.height), color_of(l.color, kRefColor),
        l.dashed ? " stroke-dasharray=\"4 3\"" : "");
  }
}

void render_ref_labels(std::string& out, const Panel& p, const View& v, Placer& placer) {
  const Rect& r = v.r;
  constexpr double fs = layout::kLabelFontPx;
  out += "<g class=\"rl\">\n";
  // Horizontal line labels: at the left end above or below the line, then the right end, then
  // further along it.
  for (const HLine& h : p.hlines) {
    const double y = v.map_y(h.y);
    if (h.label.empty() || std::isnan(y) || y < r.y || y > r.y + r.height) continue;
    std::vector<Candidate> cs;
    for (const double f : {0.0, 1.0, 0.5, 0.25, 0.75}) {
      const Anchor a = f == 1.0 ? Anchor::kEnd : Anchor::kStart;
      const double x = f == 1.0 ? r.x + r.width - 4.0 : r.x + 4.0 + f * r.width;
      cs.push_back({x, y - 3.0, a});
      cs.push_back({x, y + 11.0, a});
    }
    const Candidate c = placer.place(h.label, fs, cs);
    put(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"{}\" style=\"fill:{}\">{}</text>\n", px(c.x),
        px(c.y), anchor_name(c.anchor), color_of(h.color, kRefColor), xml_escape(h.label));
  }
  // Vertical line labels: beside the line, from the top down, on its right (left near the
  // right edge), then on the other side.
  for (const VLine& l : p.vlines) {
    const double x = v.map_x(l.x);
    if (l.label.empty() || std::isnan(x) || x < r.x || x > r.x + r.width) continue;
    const bool right_side = x > r.x + 0.75 * r.width;
    std::vector<Candidate> cs;
    for (const bool flip : {false, true}) {
      const bool left = right_side != flip;
      for (double y = r.y + 11.0; y <= r.y + r.height - 2.0; y += 12.0)
        cs.push_back({left ? x - 3.0 : x + 3.0, y, left ? Anchor::kEnd : Anchor::kStart});
    }
    const Candidate c = placer.place(l.label, fs, cs);
    put(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"{}\" style=\"fill:{}\">{}</text>\n", px(c.x),
        px(c.y), anchor_name(c.anchor), color_of(l.color, kRefColor), xml_escape(l.label));
  }
  out += "</g>\n";
}

void render_markers(std::string& out, const Panel& p, const View& v, Placer& placer) {
  const Rect& r = v.r;
  constexpr double fs = layout::kLabelFontPx;
  for (const Marker& m : p.markers) {
    const Pt c{v.map_x(m.x), v.map_y(m.y)};
    if (std::isnan(c.x) || std::isnan(c.y) || !inside(r, c)) continue;
    const std::string color = color_of(m.color, kMarkerColor);
    put(out, "<circle cx=\"{}\" cy=\"{}\" r=\"3\" fill=\"{}\"/>\n", px(c.x), px(c.y), color);
    if (m.label.empty()) continue;
    // Beside the dot (the side away from the near edge first), then further above and below.
    const bool right_side = c.x > r.x + 0.75 * r.width;
    std::vector<Candidate> cs;
    for (double dy : {-5.0, 13.0, -17.0, 25.0, -29.0, 37.0, -41.0, 49.0})
      for (const bool flip : {false, true}) {
        const bool left = right_side != flip;
        cs.push_back(
            {left ? c.x - 5.0 : c.x + 5.0, c.y + dy, left ? Anchor::kEnd : Anchor::kStart});
      }
    const Candidate at = placer.place(m.label, fs, cs);
    put(out,
        "<text class=\"ml\" x=\"{}\" y=\"{}\" text-anchor=\"{}\" style=\"fill:{}\">{}</text>\n",
        px(at.x), px(at.y), anchor_name(at.anchor), color, xml_escape(m.label));
  }
}

// ---- legend ---------------------------------------------------------------------------------
constexpr double kLgPad = 5.0, kLgRow = 14.0, kLgSample = 18.0, kLgGap = 4.0, kLgInset = 6.0;

std::vector<std::size_t> legend_entries(const Panel& p) {
  std::vector<std::size_t> entries;
  for (std::size_t i = 0; i < p.series.size(); ++i)
    if (!p.series[i].label.empty()) entries.push_back(i);
  return entries;
}

// Width and height of the legend box; 0 x 0 without entries.
std::pair<double, double> legend_size(const Panel& p) {
  double text_w = 0.0;
  const std::vector<std::size_t> entries = legend_entries(p);
  for (const std::size_t i : entries)
    text_w = std::max(text_w, text_width(p.series[i].label, layout::kCharEm * layout::kTextFontPx));
  if (entries.empty()) return {0.0, 0.0};
  return {kLgPad + kLgSample + kLgGap + text_w + kLgPad,
          kLgPad * 2.0 + kLgRow * static_cast<double>(entries.size()) - 2.0};
}

// Whether any drawn segment of the panel's series crosses the box (or a point lies in it).
bool covers_data(const Panel& p, const View& v, const Rect& box) {
  const Rect b{box.x - 2.0, box.y - 2.0, box.width + 4.0, box.height + 4.0};
  for (const Series& s : p.series) {
    std::optional<Pt> prev;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      const Pt q{v.map_x(s.x[i]), v.map_y(s.y[i])};
      if (std::isnan(q.x) || std::isnan(q.y)) {
        prev.reset();
        continue;
      }
      double t0 = 0.0, t1 = 1.0;
      if (prev ? clip_segment(b, *prev, q, t0, t1) : inside(b, q)) return true;
      prev = q;
    }
  }
  return false;
}

// Where the legend box goes: the place its LegendPlace says; kAuto: the first corner (top right,
// top left, bottom right, bottom left) where it covers no data. nullopt: no legend.
std::optional<Rect> legend_box(const Panel& p, const View& v) {
  const auto [w, h] = legend_size(p);
  if (p.legend == LegendPlace::kNone || w == 0.0) return std::nullopt;
  const Rect& r = v.r;
  const auto corner = [&](LegendPlace place) {
    const bool left = place == LegendPlace::kTopLeft || place == LegendPlace::kBottomLeft;
    const bool top = place == LegendPlace::kTopLeft || place == LegendPlace::kTopRight;
    return Rect{left ? r.x + kLgInset : r.x + r.width - kLgInset - w,
                top ? r.y + kLgInset : r.y + r.height - kLgInset - h, w, h};
  };
  if (p.legend == LegendPlace::kRight) return Rect{r.x + r.width + layout::kLegendGap, r.y, w, h};
  if (p.legend != LegendPlace::kAuto) return corner(p.legend);
  for (const LegendPlace c : {LegendPlace::kTopRight, LegendPlace::kTopLeft,
                              LegendPlace::kBottomRight, LegendPlace::kBottomLeft}) {
    const Rect b = corner(c);
    if (!covers_data(p, v, b)) return b;
  }
  return std::nullopt;  // the caller makes headroom
}

void render_legend(std::string& out, const Panel& p, const Rect& box) {
  out += "<g class=\"legend\">\n";
  put(out, "<rect class=\"lg\" x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>\n", px(box.x),
      px(box.y), px(box.width), px(box.height));
  const std::vector<std::size_t> entries = legend_entries(p);
  for (std::size_t k = 0; k < entries.size(); ++k) {
    const Series& s = p.series[entries[k]];
    const double base = box.y + kLgPad + 10.0 + kLgRow * static_cast<double>(k);
    put(out, "<line class=\"s\" x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\"{}/>\n",
        px(box.x + kLgPad), px(base - 4.0), px(box.x + kLgPad + kLgSample), px(base - 4.0),
        series_color(s, entries[k]), s.dashed ? " stroke-dasharray=\"6 3\"" : "");
    put(out, "<text x=\"{}\" y=\"{}\">{}</text>\n", px(box.x + kLgPad + kLgSample + kLgGap),
        px(base), xml_escape(s.label));
  }
  out += "</g>\n";
}

void render_panel(std::string& out, const Figure& f, std::size_t index) {
  const Panel& p = f.panels[index];
  for (const Series& s : p.series) {
    if (s.x.size() != s.y.size()) {
      throw std::invalid_argument(
          fmt::format("svg_plot: series '{}' in {} has {} x values but {} y values", s.label,
                      panel_name(p, index), s.x.size(), s.y.size()));
    }
  }
  check_range(p, index, "x", p.x_min, p.x_max, p.log_x);
  check_range(p, index, "y", p.y_min, p.y_max, p.log_y);
  if (p.y_step && !(std::isfinite(*p.y_step) && *p.y_step > 0.0)) {
    throw std::invalid_argument(fmt::format("svg_plot: {} has y_step = {}; it must be > 0",
                                            panel_name(p, index), *p.y_step));
  }

  const Rect r = plot_area(f, index);
  const auto view = [&](std::optional<double> y_top) {
    try {
      return make_view(p, r, y_top);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(fmt::format("svg_plot: {}: {}", panel_name(p, index), e.what()));
    }
  };
  View v = view(std::nullopt);
  std::optional<Rect> legend = legend_box(p, v);
  if (!legend && p.legend == LegendPlace::kAuto && legend_size(p).first > 0.0) {
    // No free corner: raise the top of the y axis until the data stays below the legend box
    // (a fixed y_max cannot move: then the corner that covers the least, top right).
    const double free_px = kLgInset + legend_size(p).second + 4.0;
    const double f_free = std::min(0.9, free_px / r.height);
    double top = -std::numeric_limits<double>::infinity();
    for (const Series& s : p.series)
      for (std::size_t i = 0; i < s.x.size(); ++i)
        if (v.x_in_range(s.x[i]) && std::isfinite(s.y[i])) top = std::max(top, s.y[i]);
    if (std::isfinite(top) && !p.y_max && !p.log_y)
      v = view((top - f_free * v.y.lo) / (1.0 - f_free));
    Panel top_right = p;
    top_right.legend = LegendPlace::kTopRight;
    legend = legend_box(top_right, v);
  }
  const double cell_x = r.x - layout::kMarginLeft;
  const double cell_y = r.y - layout::kMarginTop;
  const double cell_w = static_cast<double>(f.panel_width);
  Placer placer(Rect{cell_x, cell_y, cell_w, static_cast<double>(f.panel_height)});
  if (legend) placer.occupy(*legend);

  out += "<g class=\"panel\">\n";
  const std::string clip_id = fmt::format("nl-clip-{}", index);
  put(out,
      "<defs><clipPath id=\"{}\"><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>"
      "</clipPath></defs>\n",
      clip_id, px(r.x), px(r.y), px(r.width), px(r.height));
  if (!p.title.empty()) {
    placer.occupy(text_box(p.title, r.x + r.width / 2.0, cell_y + 18.0, Anchor::kMiddle,
                           layout::kTitleFontPx));
    put(out, "<text class=\"pt\" x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
        px(r.x + r.width / 2.0), px(cell_y + 18.0), xml_escape(p.title));
  }
  render_grid(out, v);
  put(out, "<rect class=\"fr\" x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>\n", px(r.x), px(r.y),
      px(r.width), px(r.height));
  render_tick_labels(out, v, placer);
  if (!p.x_label.empty()) {
    placer.occupy(text_box(p.x_label, r.x + r.width / 2.0, r.y + r.height + 32.0, Anchor::kMiddle,
                           layout::kTextFontPx));
    put(out, "<text class=\"al\" x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
        px(r.x + r.width / 2.0), px(r.y + r.height + 32.0), xml_escape(p.x_label));
  }
  if (!p.y_label.empty()) {
    const double lx = cell_x + 14.0, ly = r.y + r.height / 2.0;
    // Rotated by -90 deg about its anchor: the box turns on its side.
    const Rect flat = text_box(p.y_label, lx, ly, Anchor::kMiddle, layout::kTextFontPx);
    placer.occupy(Rect{lx - (ly - flat.y), ly - flat.width / 2.0, flat.height, flat.width});
    put(out,
        "<text class=\"al\" x=\"{0}\" y=\"{1}\" text-anchor=\"middle\" "
        "transform=\"rotate(-90 {0} {1})\">{2}</text>\n",
        px(lx), px(ly), xml_escape(p.y_label));
  }

  const Rect clip{r.x - kClipGrow, r.y - kClipGrow, r.width + 2.0 * kClipGrow,
                  r.height + 2.0 * kClipGrow};
  put(out, "<g clip-path=\"url(#{})\">\n", clip_id);
  render_ref_lines(out, p, v);
  for (std::size_t i = 0; i < p.series.size(); ++i) render_series(out, v, p.series[i], i, clip);
  out += "</g>\n";
  render_markers(out, p, v, placer);
  render_ref_labels(out, p, v, placer);
  if (legend) render_legend(out, p, *legend);
  out += "</g>\n";
}

constexpr std::string_view kStyle =
    "<style>\n"
    "text{font-family:sans-serif;font-size:11px;fill:#222}\n"
    ".ft{font-size:15px;font-weight:bold}\n"
    ".nt text{font-family:monospace;font-size:11px;white-space:pre}\n"
    ".pt{font-size:12px;font-weight:bold}\n"
    ".tl text{font-size:10px;fill:#444}\n"
    ".rl text,.ml{font-size:10px}\n"
    ".grid line{stroke-width:0.8}\n"
    ".ma{stroke:#d9d9d9}\n"
    ".mi{stroke:#efefef}\n"
    ".fr{fill:none;stroke:#444;stroke-width:1}\n"
    ".s{fill:none;stroke-width:1.5;stroke-linejoin:round;stroke-linecap:round}\n"
    ".lg{fill:#fff;fill-opacity:0.85;stroke:#aaa;stroke-width:0.8}\n"
    "</style>\n";

}  // namespace

// ---- public building blocks ------------------------------------------------------------------

std::string format_number(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  if (v == 0.0) return "0";
  const double a = std::fabs(v);
  if (a >= 0.01 && a < 1000.0) return significant(v, 4);
  int e3 = engineering_exponent(a);
  if (!in_si_range(e3)) return fmt::format("{:.3g}", v);
  // Three significant digits round 999.5 up to 1000: carry into the next prefix (this also
  // catches log10 landing just below a decade).
  if (std::fabs(v / std::pow(10.0, e3)) >= 999.5 && in_si_range(e3 + 3)) e3 += 3;
  return significant(v / std::pow(10.0, e3), 3) + std::string(si_prefix(e3));
}

Axis linear_axis(double data_lo, double data_hi, int target_count, std::optional<double> fixed_lo,
                 std::optional<double> fixed_hi, double step) {
  if ((fixed_lo && !std::isfinite(*fixed_lo)) || (fixed_hi && !std::isfinite(*fixed_hi)) ||
      (fixed_lo && fixed_hi && !(*fixed_lo < *fixed_hi))) {
    throw std::invalid_argument("linear_axis: fixed range must be finite with min < max");
  }
  if (!(step >= 0.0) || !std::isfinite(step)) {
    throw std::invalid_argument("linear_axis: tick step must be finite and >= 0");
  }
  const bool have_data = std::isfinite(data_lo) && std::isfinite(data_hi) && data_lo <= data_hi;
  double lo = 0.0, hi = 1.0;
  if (fixed_lo && fixed_hi) {
    lo = *fixed_lo;
    hi = *fixed_hi;
  } else if (fixed_lo) {
    lo = *fixed_lo;
    hi = have_data && data_hi > lo ? data_hi : lo + degenerate_half_width(lo);
  } else if (fixed_hi) {
    hi = *fixed_hi;
    lo = have_data && data_lo < hi ? data_lo : hi - degenerate_half_width(hi);
  } else if (have_data) {
    lo = data_lo;
    hi = data_hi;
    // Equal (to working precision) data: a window around the value instead of a zero division.
    if (hi - lo <= 1e-12 * std::max(std::fabs(lo), std::fabs(hi))) {
      const double mid = 0.5 * (lo + hi), d = degenerate_half_width(mid);
      lo = mid - d;
      hi = mid + d;
    }
  }

  Axis a;
  a.log = false;
  if (step <= 0.0) step = nice_step((hi - lo) / static_cast<double>(std::max(1, target_count)));
  if (!fixed_lo) lo = std::floor(lo / step + kTickEps) * step;
  if (!fixed_hi) hi = std::ceil(hi / step - kTickEps) * step;
  if ((hi - lo) / step > kMaxTicks) {
    throw std::invalid_argument(fmt::format(
        "linear_axis: tick step {} gives more than {} ticks on [{}, {}]", step, kMaxTicks, lo, hi));
  }
  a.lo = lo;
  a.hi = hi;
  const auto k0 = static_cast<std::int64_t>(std::ceil(lo / step - kTickEps));
  const auto k1 = static_cast<std::int64_t>(std::floor(hi / step + kTickEps));
  for (std::int64_t k = k0; k <= k1; ++k) {
    double t = static_cast<double>(k) * step;
    if (k == 0) t = 0.0;
    a.major.push_back(t);
  }
  a.labels = linear_labels(a.major, step);
  return a;
}

Axis log_axis(double data_lo, double data_hi, std::optional<double> fixed_lo,
              std::optional<double> fixed_hi) {
  auto positive = [](const std::optional<double>& v) {
    return !v || (std::isfinite(*v) && *v > 0.0);
  };
  if (!positive(fixed_lo) || !positive(fixed_hi) ||
      (fixed_lo && fixed_hi && !(*fixed_lo < *fixed_hi))) {
    throw std::invalid_argument("log_axis: fixed range must be finite, > 0, with min < max");
  }
  const bool have_data =
      std::isfinite(data_lo) && std::isfinite(data_hi) && data_lo > 0.0 && data_lo <= data_hi;
  // Work in decades (log10 of the data).
  double llo = 0.0, lhi = 1.0;
  if (fixed_lo) llo = std::log10(*fixed_lo);
  if (fixed_hi) lhi = std::log10(*fixed_hi);
  if (!fixed_lo) {
    if (have_data) {
      llo = std::floor(std::log10(data_lo) + kTickEps);
    } else if (fixed_hi) {
      llo = std::floor(lhi - 1.0 + kTickEps);
    }
  }
  if (!fixed_hi) {
    if (have_data) {
      lhi = std::ceil(std::log10(data_hi) - kTickEps);
    } else if (fixed_lo) {
      lhi = std::ceil(llo + 1.0 - kTickEps);
    }
  }
  if (!(llo < lhi)) {  // all data in one decade boundary, or data beyond the fixed end
    if (!fixed_hi) {
      lhi = std::floor(llo + kTickEps) + 1.0;
    } else {
      llo = std::ceil(lhi - kTickEps) - 1.0;
    }
  }

  Axis a;
  a.log = true;
  a.lo = fixed_lo ? *fixed_lo : std::pow(10.0, llo);
  a.hi = fixed_hi ? *fixed_hi : std::pow(10.0, lhi);
  if (lhi - llo > 3.0 * kMaxTicks) throw std::invalid_argument("log_axis: range too wide");

  const auto k0 = static_cast<int>(std::ceil(llo - kTickEps));
  const auto k1 = static_cast<int>(std::floor(lhi + kTickEps));
  const int decades = k1 - k0 + 1;
  const int every = std::max(1, (decades + 7) / 8);  // at most about 8 labels
  for (int k = k0; k <= k1; ++k) {
    const double d = std::pow(10.0, k);
    a.major.push_back(d);
    a.labels.push_back(((k % every) + every) % every == 0 ? format_number(d) : std::string());
  }
  if (lhi - llo <= 12.0) {
    const auto m0 = static_cast<int>(std::floor(llo + kTickEps));
    const auto m1 = static_cast<int>(std::ceil(lhi - kTickEps));
    for (int k = m0; k < m1; ++k) {
      for (int m = 2; m <= 9; ++m) {
        const double t = m * std::pow(10.0, k);
        if (t >= a.lo * (1.0 - kTickEps) && t <= a.hi * (1.0 + kTickEps)) a.minor.push_back(t);
      }
    }
  }
  // A range narrower than a decade has at most one decade tick: label the 2s and 5s as well.
  if (a.major.size() < 2) {
    std::vector<std::pair<double, std::string>> ticks;
    for (std::size_t i = 0; i < a.major.size(); ++i) ticks.emplace_back(a.major[i], a.labels[i]);
    std::vector<double> rest;
    for (double t : a.minor) {
      const double m = t / std::pow(10.0, std::floor(std::log10(t) + kTickEps));
      if (std::fabs(m - 2.0) < 1e-6 || std::fabs(m - 5.0) < 1e-6) {
        ticks.emplace_back(t, format_number(t));
      } else {
        rest.push_back(t);
      }
    }
    std::sort(ticks.begin(), ticks.end());
    a.major.clear();
    a.labels.clear();
    for (auto& [t, label] : ticks) {
      a.major.push_back(t);
      a.labels.push_back(std::move(label));
    }
    a.minor = std::move(rest);
  }
  return a;
}

double header_height(const Figure& figure) {
  const bool titled = !figure.title.empty();
  if (!titled && figure.notes.empty()) return 0.0;
  return (titled ? layout::kTitleHeight : 0.0) +
         layout::kNoteHeight * static_cast<double>(figure.notes.size()) + layout::kHeaderPad;
}

Rect plot_area(const Figure& figure, std::size_t index) {
  if (figure.columns < 1) {
    throw std::invalid_argument(
        fmt::format("svg_plot: figure has columns = {}; it must be >= 1", figure.columns));
  }
  const double w = figure.panel_width - layout::kMarginLeft - layout::kMarginRight;
  const double h = figure.panel_height - layout::kMarginTop - layout::kMarginBottom;
  if (w < 20.0 || h < 20.0) {
    throw std::invalid_argument(fmt::format(
        "svg_plot: panel size {} x {} px leaves no room to plot (need at least {} x {})",
        figure.panel_width, figure.panel_height, layout::kMarginLeft + layout::kMarginRight + 20.0,
        layout::kMarginTop + layout::kMarginBottom + 20.0));
  }
  const auto cols = static_cast<std::size_t>(figure.columns);
  const double cell_x = static_cast<double>(index % cols) * figure.panel_width;
  const double cell_y =
      header_height(figure) + static_cast<double>(index / cols) * figure.panel_height;
  double plot_w = w;
  if (index < figure.panels.size() && figure.panels[index].legend == LegendPlace::kRight)
    plot_w = std::max(20.0, w - legend_size(figure.panels[index]).first - layout::kLegendGap);
  return {cell_x + layout::kMarginLeft, cell_y + layout::kMarginTop, plot_w, h};
}

std::string render_svg(const Figure& figure) {
  (void)plot_area(figure, 0);  // validates columns and panel size even for an empty figure
  const std::size_t n = figure.panels.size();
  const auto cols = static_cast<std::size_t>(figure.columns);
  const std::size_t used_cols = std::max<std::size_t>(1, std::min(cols, n));
  const std::size_t rows = n == 0 ? 0 : (n + cols - 1) / cols;
  const double header = header_height(figure);
  const auto width = static_cast<long>(used_cols) * figure.panel_width;
  const auto height =
      static_cast<long>(std::ceil(header)) + static_cast<long>(rows) * figure.panel_height;

  std::string out;
  out.reserve(16384);
  put(out,
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" "
      "viewBox=\"0 0 {0} {1}\">\n",
      width, std::max(height, 1L));
  out += kStyle;
  out += "<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>\n";
  double y = 0.0;
  if (!figure.title.empty()) {
    put(out, "<text class=\"ft\" x=\"{}\" y=\"20\" text-anchor=\"middle\">{}</text>\n",
        px(static_cast<double>(width) / 2.0), xml_escape(figure.title));
    y = layout::kTitleHeight;
  }
  if (!figure.notes.empty()) {
    out += "<g class=\"nt\">\n";
    for (const std::string& note : figure.notes) {
      put(out, "<text x=\"10\" y=\"{}\" xml:space=\"preserve\">{}</text>\n", px(y + 11.0),
          xml_escape(note));
      y += layout::kNoteHeight;
    }
    out += "</g>\n";
  }
  for (std::size_t i = 0; i < n; ++i) render_panel(out, figure, i);
  out += "</svg>\n";
  return out;
}

void write_svg(const Figure& figure, const std::string& path) {
  const std::string svg = render_svg(figure);
  auto fail = [&](int err) {
    return std::runtime_error(fmt::format("cannot write SVG plot to '{}': {}", path,
                                          std::generic_category().message(err)));
  };
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) throw fail(errno);
  const std::size_t written = std::fwrite(svg.data(), 1, svg.size(), file);
  int err = written == svg.size() ? 0 : errno;
  if (std::fclose(file) != 0 && err == 0) err = errno;
  if (written != svg.size() && err == 0) err = EIO;
  if (err != 0) {
    std::remove(path.c_str());  // no half-written plot that looks valid
    throw fail(err);
  }
}

}  // namespace nanoloop::daemon
