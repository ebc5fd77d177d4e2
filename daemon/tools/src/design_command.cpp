#include "nanoloop/daemon/design_command.hpp"

#include <fmt/format.h>

#include <cmath>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "nanoloop/controllers/damping_injection.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"
#include "nanoloop/controllers/positive_feedback.hpp"
#include "nanoloop/daemon/controller_params.hpp"
#include "nanoloop/daemon/json_number.hpp"
#include "nanoloop/daemon/model_file.hpp"
#include "nanoloop/daemon/safety_gate.hpp"
#include "nanoloop/daemon/svg_plot.hpp"
#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon {

namespace c = nanoloop::controllers;
using nlohmann::json;

namespace {

constexpr double kTwoPi = 2.0 * M_PI;

// "--mode SIGMA2,A1,W2 '1,2': expected 3 comma-separated numbers, got 2".
std::vector<double> parse_list(const std::string& text, const std::string& flag, std::size_t n) {
  std::vector<double> v;
  for (const std::string_view item : hal::split(text, ',')) {
    const std::optional<double> x = hal::parse_finite(item);
    if (!x)
      throw std::invalid_argument(
          fmt::format("{} '{}': '{}' is not a finite number", flag, text, item));
    v.push_back(*x);
  }
  if (v.size() != n)
    throw std::invalid_argument(fmt::format("{} '{}': expected {} comma-separated numbers, got {}",
                                            flag, text, n, v.size()));
  return v;
}

json poles_json(const std::vector<c::Complex>& p) {
  json a = json::array();
  for (const c::Complex& z : p) a.push_back({z.real(), z.imag()});
  return a;
}

json modes_json(const std::vector<c::Mode>& modes) {
  json a = json::array();
  for (const c::Mode& m : modes)
    a.push_back({{"sigma2", m.sigma2},
                 {"a1", m.a1},
                 {"w2", m.w2},
                 {"f_hz", m.w_rad_s() / kTwoPi},
                 {"zeta", m.zeta()}});
  return a;
}

struct Common {
  bool json_out = false;
  std::string plot;
  int pade_order = 6;
  double rate_hz = 0.0;  ///< > 0: also the sampled loop at this rate, judged by the stability gate
};

void add_common(CLI::App* sub, Common& common) {
  sub->add_flag("--json", common.json_out, "print one JSON object instead of the summary");
  sub->add_option("--plot", common.plot,
                  "write an SVG: Bode of L, S, T with margins, and the step response");
  sub->add_option(
         "--pade-order", common.pade_order,
         "order of the Pade approximant of the dead time for closed-loop poles and the step")
      ->check(CLI::Range(1, 12));
  sub->add_option(
         "--rate-hz", common.rate_hz,
         "also analyse the sampled loop at this loop rate (Tustin controller, held plant), as "
         "the stability gate of nanoloopd judges it")
      ->check(CLI::Range(100.0, 200000.0));
}

[[noreturn]] void fail(int code, const std::string& message) {
  std::cerr << "nanoloop design: " << message << "\n";
  throw CLI::RuntimeError(code);
}

void finish(const std::string& method, json design, const c::TransferFunction& plant,
            const c::TwoDof& controller, const Common& common) {
  c::AnalysisOptions opt;
  opt.pade_order = common.pade_order;
  c::Loop loop(plant, controller);
  DesignReport r{method, std::move(design), loop, loop.analyze(opt)};
  std::optional<GateVerdict> sampled;
  if (common.rate_hz > 0) {
    GatePlant p;
    p.model = plant;
    p.source = "the design plant";
    sampled =
        judge_controller(p, c::discretize(controller, 1.0 / common.rate_hz), GateFloors{}, false);
  }
  // A program reading the JSON needs the numbers most when the loop is unstable: the whole
  // object first, then exit 3.
  if (common.json_out) {
    json j = to_json(r);
    if (sampled) j["sampled"] = to_json(*sampled);
    std::cout << j.dump(2) << "\n";
  }
  if (!r.analysis.stable) {
    std::ostringstream os;
    os << "the closed loop is unstable: poles in the right half plane:";
    for (const c::Complex& p : r.analysis.closed_loop_poles)
      if (p.real() >= 0) os << " " << p.real() << (p.imag() >= 0 ? "+" : "") << p.imag() << "j";
    if (r.analysis.pade_order > 0)
      os << " (dead time as a Pade [" << r.analysis.pade_order << "/" << r.analysis.pade_order
         << "])";
    fail(3, os.str());
  }
  if (!common.json_out) {
    std::cout << summary(r);
    if (sampled)
      std::cout << fmt::format("sampled loop at {} Hz (the stability gate's analysis): {}\n",
                               common.rate_hz, sampled->text);
  }
  if (sampled && !sampled->stable)
    fail(3, fmt::format("at {} Hz the {}", common.rate_hz, sampled->text));
  if (!common.plot.empty()) {
    try {
      write_design_plot(r, common.plot);
    } catch (const std::exception& e) {
      fail(2, e.what());
    }
    if (!common.json_out) std::cout << "plot written to " << common.plot << "\n";
  }
}

template <class F>
void guarded(F&& f) {
  try {
    f();
  } catch (const CLI::Error&) {
    throw;
  } catch (const std::invalid_argument& e) {
    fail(2, e.what());
  }
}

}  // namespace

json to_json(const DesignReport& r) {
  const c::LoopAnalysis& a = r.analysis;
  json j = r.design;
  j["method"] = r.method;
  json crossings = json::array();
  for (double f : a.gain_crossovers_hz) {
    double m = std::fmod(r.loop.loop_phase_deg(kTwoPi * f) + 180.0, 360.0);
    if (m > 180) m -= 360;
    if (m <= -180) m += 360;
    crossings.push_back({{"hz", f}, {"phase_margin_deg", m}});
  }
  j["loop"] = {
      {"crossover_hz", json_number(a.crossover_hz)},
      {"phase_margin_deg", json_number(a.phase_margin_deg)},
      {"lower_gain_margin_db", a.lower_gain_margin ? json(a.lower_gain_margin->db) : json(nullptr)},
      {"lower_gain_margin_hz",
       a.lower_gain_margin ? json(a.lower_gain_margin->frequency_hz) : json(nullptr)},
      {"upper_gain_margin_db", a.upper_gain_margin ? json(a.upper_gain_margin->db) : json(nullptr)},
      {"upper_gain_margin_hz",
       a.upper_gain_margin ? json(a.upper_gain_margin->frequency_hz) : json(nullptr)},
      {"gain_crossovers", crossings},
  };
  j["closed_loop"] = {
      {"bandwidth_hz", json_number(a.bandwidth_hz)},
      {"band_edge_3db_hz", json_number(a.band_edge_3db_hz)},
      {"peak_T_db", a.peak_T_db},
      {"peak_T_hz", a.peak_T_hz},
      {"peak_S_db", a.peak_S_db},
      {"peak_S_hz", a.peak_S_hz},
      {"peak_E_db", a.peak_E_db},
      {"peak_E_hz", a.peak_E_hz},
      {"stable", a.stable},
      {"pade_order", a.pade_order},
      {"poles", poles_json(a.closed_loop_poles)},
  };
  j["step"] = {
      {"overshoot_pct", json_number(a.step.overshoot_pct)},
      {"settling_time_ms", json_number(a.step.settling_time_s * 1e3)},
      {"rise_time_ms", json_number(a.step.rise_time_s * 1e3)},
      {"final_value", json_number(a.step.final_value)},
      {"settled", a.step.settled},
      {"simulated_ms", a.step.duration_s * 1e3},
  };
  return j;
}

namespace {

// Fixed decimals without a negative zero ("-0.00" for a peak of |T| a hair below 0 dB).
std::string fixed(double v, int decimals) {
  std::string t = fmt::format("{:.{}f}", v, decimals);
  if (t.find_first_not_of("-0.") == std::string::npos && t.front() == '-') t.erase(0, 1);
  return t;
}

// The design's own crossover parameter, if the method has one (pid-alpha's fc).
std::optional<double> design_fc_hz(const DesignReport& r) {
  if (r.design.contains("spec") && r.design["spec"].contains("fc_hz") &&
      r.design["spec"]["fc_hz"].is_number())
    return r.design["spec"]["fc_hz"].get<double>();
  return std::nullopt;
}

std::string phase_margin_text(const c::LoopAnalysis& a) {
  if (!std::isfinite(a.phase_margin_deg)) return "phase margin: no gain crossover";
  // phase_margin_deg is signed: 180 + arg L at the crossover, wrapped. Its size is the margin;
  // the sign says on which side of -180 the phase is. With one crossover a negative sign means
  // unstable; with several (a resonant loop crossing |L| = 1 more than once) it does not, the
  // closed-loop poles decide.
  const double pm = std::abs(a.phase_margin_deg);
  if (a.gain_crossovers_hz.size() <= 1 || a.phase_margin_deg >= 0)
    return fmt::format("phase margin {} deg{}", fixed(pm, 1),
                       a.phase_margin_deg >= 0 ? "" : " (lag side: arg L is past -180 deg)");
  return fmt::format("phase margin {} deg (lag side: arg L = {} deg, {} deg past -180)",
                     fixed(pm, 1), fixed(-180.0 + a.phase_margin_deg, 1), fixed(pm, 1));
}

}  // namespace

std::string summary(const DesignReport& r) {
  const c::LoopAnalysis& a = r.analysis;
  std::ostringstream os;
  os << r.method << " design\n";
  for (const auto& [group, values] : r.design.items()) {
    if (!values.is_object()) continue;
    os << fmt::format("  {:<12} ", group);  // at least one space after a long group name
    bool first = true;
    for (const auto& [k, v] : values.items()) {
      if (!v.is_number()) continue;
      os << (first ? "" : ", ") << k << " = " << fmt::format("{:.5g}", v.get<double>());
      first = false;
    }
    os << "\n";
  }
  if (r.design.contains("controller"))
    os << "  C(s)         " << r.design["controller"].get<std::string>() << "\n";
  const auto opt_margin = [](const std::optional<c::Margin>& m) {
    return m ? fmt::format("{} dB at {:.1f} Hz", fixed(m->db, 2), m->frequency_hz)
             : std::string("none");
  };
  const std::optional<double> fc = design_fc_hz(r);
  const std::string design_fc = fc ? fmt::format("; design fc {:.4g} Hz", *fc) : std::string();
  if (a.gain_crossovers_hz.size() > 1) {
    std::vector<std::string> fs;
    for (double f : a.gain_crossovers_hz) fs.push_back(fmt::format("{:.1f}", f));
    os << fmt::format("  loop         gain crossovers (|L| = 1) at {} Hz{}\n", fmt::join(fs, ", "),
                      design_fc);
    os << fmt::format("               nearest -1: {:.1f} Hz, {}\n", a.crossover_hz,
                      phase_margin_text(a));
    os << fmt::format(
        "               (with several crossovers the margin is the phase rotation at the one "
        "nearest\n"
        "               -1; its side does not decide stability, the closed-loop poles do: {})\n",
        a.stable ? "stable" : "unstable");
  } else {
    os << fmt::format("  loop         crossover {:.1f} Hz (|L| = 1{}), {}\n", a.crossover_hz,
                      design_fc, phase_margin_text(a));
  }
  os << "               gain margin down " << opt_margin(a.lower_gain_margin) << ", up "
     << opt_margin(a.upper_gain_margin) << "\n";
  os << fmt::format("  closed loop  -3 dB bandwidth {:.1f} Hz, +-3 dB band edge {:.1f} Hz\n",
                    a.bandwidth_hz, a.band_edge_3db_hz);
  os << fmt::format("               peak |T| {} dB at {:.1f} Hz, peak |S| {} dB at {:.1f} Hz\n",
                    fixed(a.peak_T_db, 2), a.peak_T_hz, fixed(a.peak_S_db, 2), a.peak_S_hz);
  const c::Complex least = a.closed_loop_poles.empty() ? c::Complex{} : a.closed_loop_poles.front();
  os << fmt::format(
      "               {} poles{}; nearest the imaginary axis {:.4g} {:+.4g}j rad/s ({:.1f} Hz)\n",
      a.closed_loop_poles.size(),
      a.pade_order ? fmt::format(" (dead time as Pade [{0}/{0}])", a.pade_order) : "", least.real(),
      std::abs(least.imag()), std::abs(least) / kTwoPi);
  const std::string settling =
      a.step.settled && std::isfinite(a.step.settling_time_s)
          ? fmt::format("{:.2f} ms", a.step.settling_time_s * 1e3)
          : fmt::format("not within the simulated {:.4g} ms", a.step.duration_s * 1e3);
  os << fmt::format("  step         overshoot {:.1f} %, settling (2 %) {}, rise {:.3f} ms\n",
                    a.step.overshoot_pct, settling, a.step.rise_time_s * 1e3);
  os << "               (continuous model. `nanoloop simulate` runs the sampled loop: its "
        "zero-order hold\n"
        "               adds half a sample of delay, so it overshoots more and its ringing decays "
        "at\n"
        "               another rate: its settling time differs too)\n";
  return os.str();
}

namespace {

// The design's inputs as "key value" pairs (plant, spec, and for ppf/pvpf the coefficients it
// was given), for the figure's title and notes.
std::string parameters(const json& group) {
  std::vector<std::string> kv;
  for (const auto& [k, v] : group.items())
    if (v.is_number()) kv.push_back(fmt::format("{} {:.5g}", k, v.get<double>()));
  return fmt::format("{}", fmt::join(kv, ", "));
}

// A phase tick step of 45 x 2^k deg: at most about ten ticks over the span.
double phase_step(double span_deg) {
  double step = 45.0;
  while (span_deg / step > 10.0) step *= 2.0;
  return step;
}

}  // namespace

Figure design_figure(const DesignReport& r) {
  const c::LoopAnalysis& a = r.analysis;
  const c::Loop& loop = r.loop;
  const bool several = a.gain_crossovers_hz.size() > 1;
  std::vector<double> f, lm, sm, tm, lp, pm_, cym, crm;
  const double wlo = a.w_min_rad_s;
  // Up to 30x the highest frequency of interest: beyond it a dead time only spins the phase.
  double f_top =
      std::max({std::isfinite(a.crossover_hz) ? a.crossover_hz : 0.0, a.peak_T_hz, a.peak_S_hz,
                a.upper_gain_margin ? a.upper_gain_margin->frequency_hz : 0.0});
  for (double fc : a.gain_crossovers_hz) f_top = std::max(f_top, fc);
  const double whi = std::min(a.w_max_rad_s, 30.0 * kTwoPi * f_top);
  const int n = 2000;
  // The phase of L as Loop gives it is continuous in w (unwrapped); shifted by a whole number of
  // turns so that at the crossover it reads -180 + the (signed) phase margin.
  double shift = 0.0;
  if (std::isfinite(a.crossover_hz)) {
    const double at_fc = loop.loop_phase_deg(kTwoPi * a.crossover_hz);
    shift = 360.0 * std::round((-180.0 + a.phase_margin_deg - at_fc) / 360.0);
  }
  const bool two_dof = loop.controller().cr.to_string() != loop.controller().cy.to_string();
  std::vector<double> re, im;
  for (int i = 0; i <= n; ++i) {
    const double w = wlo * std::pow(whi / wlo, static_cast<double>(i) / n);
    f.push_back(w / kTwoPi);
    const c::Complex L = loop.L(w);
    lm.push_back(c::db(std::abs(L)));
    sm.push_back(c::db(std::abs(loop.S(w))));
    tm.push_back(c::db(std::abs(loop.T(w))));
    lp.push_back(loop.loop_phase_deg(w) + shift);
    pm_.push_back(c::db(std::abs(loop.plant().at(w))));
    cym.push_back(c::db(std::abs(loop.controller().cy.at(w))));
    if (two_dof) crm.push_back(c::db(std::abs(loop.controller().cr.at(w))));
    re.push_back(L.real());
    im.push_back(L.imag());
  }
  Figure fig;
  const std::optional<double> fc = design_fc_hz(r);
  // The title carries what the design was given: the spec, or ppf/pvpf's coefficients.
  const char* given = r.design.contains("spec")                   ? "spec"
                      : (r.method == "ppf" || r.method == "pvpf") ? "coefficients"
                                                                  : "";
  fig.title =
      fmt::format("nanoloop design {}{}", r.method,
                  *given != '\0' ? " (" + parameters(r.design[given]) + ")" : std::string());
  fig.columns = 1;
  fig.panel_width = 900;
  fig.panel_height = 320;
  if (r.design.contains("plant")) fig.notes.push_back("plant: " + parameters(r.design["plant"]));
  std::vector<std::string> fcs;
  for (double x : a.gain_crossovers_hz) fcs.push_back(fmt::format("{:.1f}", x));
  fig.notes.push_back(fmt::format(
      "measured gain crossover{} {} Hz{}{}", several ? "s" : "", fmt::join(fcs, ", "),
      fc ? fmt::format(" (design fc {:.4g} Hz)", *fc) : std::string(),
      several ? fmt::format("; nearest -1: {:.1f} Hz", a.crossover_hz) : std::string()));
  fig.notes.push_back(
      fmt::format("{}   GM down {}   GM up {}", phase_margin_text(a),
                  a.lower_gain_margin ? fixed(a.lower_gain_margin->db, 1) + " dB" : "none",
                  a.upper_gain_margin ? fixed(a.upper_gain_margin->db, 1) + " dB" : "none"));
  fig.notes.push_back(fmt::format(
      "-3 dB bandwidth {:.1f} Hz   +-3 dB band edge {:.1f} Hz   peak |T| {} dB   peak |S| {} dB",
      a.bandwidth_hz, a.band_edge_3db_hz, fixed(a.peak_T_db, 2), fixed(a.peak_S_db, 2)));
  const bool settled = a.step.settled && std::isfinite(a.step.settling_time_s);
  fig.notes.push_back(fmt::format(
      "step (continuous model; `nanoloop simulate` shows the sampled loop): overshoot {:.1f} %   "
      "settling (2 %) {}",
      a.step.overshoot_pct,
      settled ? fmt::format("{:.2f} ms", a.step.settling_time_s * 1e3)
              : std::string("none in the simulated time")));

  Panel mag;
  mag.title = "Loop L = P Cy, sensitivity S = 1/(1+L), complementary T = y/r";
  mag.x_label = "frequency [Hz]";
  mag.y_label = "magnitude [dB]";
  mag.log_x = true;
  mag.y_min = -80;
  mag.y_max = 80;
  mag.legend = LegendPlace::kRight;
  mag.series = {{"|L|", f, lm}, {"|S|", f, sm}, {"|T|", f, tm}};
  mag.hlines.push_back({0.0, "0 dB", true});
  mag.hlines.push_back({-3.0, "-3 dB", true});
  if (std::isfinite(a.crossover_hz))
    mag.vlines.push_back(
        {a.crossover_hz, fmt::format("measured crossover {:.1f} Hz", a.crossover_hz)});
  if (fc) mag.vlines.push_back({*fc, fmt::format("design fc {:.4g} Hz", *fc), true, "#9467bd"});
  for (double x : a.gain_crossovers_hz)
    if (x != a.crossover_hz)
      mag.markers.push_back({x, 0.0, fmt::format("|L| = 1 at {:.1f} Hz", x)});
  if (std::isfinite(a.bandwidth_hz))
    mag.markers.push_back({a.bandwidth_hz, -3.0, fmt::format("BW {:.0f} Hz", a.bandwidth_hz)});
  mag.markers.push_back(
      {a.peak_S_hz, a.peak_S_db, fmt::format("S peak {} dB", fixed(a.peak_S_db, 1))});
  if (a.lower_gain_margin)
    mag.markers.push_back({a.lower_gain_margin->frequency_hz, a.lower_gain_margin->db,
                           fmt::format("GM down {} dB", fixed(a.lower_gain_margin->db, 1))});
  if (a.upper_gain_margin)
    mag.markers.push_back({a.upper_gain_margin->frequency_hz, -a.upper_gain_margin->db,
                           fmt::format("GM up {} dB", fixed(a.upper_gain_margin->db, 1))});

  Panel ph;
  ph.title = "Phase of L (unwrapped)";
  ph.x_label = "frequency [Hz]";
  ph.y_label = "phase [deg]";
  ph.log_x = true;
  ph.legend = LegendPlace::kNone;
  double lo = 0.0, hi = -360.0;
  for (double x : lp) {
    lo = std::min(lo, x);
    hi = std::max(hi, x);
  }
  const double step = phase_step(hi - lo);
  ph.y_step = step;
  ph.y_plain = true;
  ph.y_min = std::floor(lo / step) * step;
  ph.y_max = std::ceil(hi / step) * step;
  ph.series = {{"arg L", f, lp}};
  for (double k = std::ceil((*ph.y_min + 180.0) / 360.0); - 180.0 + 360.0 * k <= *ph.y_max;
       k += 1.0)
    ph.hlines.push_back(
        {-180.0 + 360.0 * k, k == 0.0 ? "-180 deg" : "", true});  // -180 - 360 k: the same point
  if (std::isfinite(a.crossover_hz)) {
    ph.vlines.push_back({a.crossover_hz, "", true});
    ph.markers.push_back({a.crossover_hz, -180.0 + a.phase_margin_deg,
                          fmt::format("PM {} deg{}", fixed(std::abs(a.phase_margin_deg), 1),
                                      a.phase_margin_deg < 0 ? " (lag side)" : "")});
  }

  Panel pc;
  pc.title = two_dof ? "Plant P and controller (u = Cr r - Cy y)" : "Plant P and controller C";
  pc.x_label = "frequency [Hz]";
  pc.y_label = "magnitude [dB, SI units]";
  pc.log_x = true;
  pc.legend = LegendPlace::kRight;
  pc.series = {{"|P|", f, pm_}, {two_dof ? "|Cy|" : "|C|", f, cym}};
  if (two_dof) pc.series.push_back({"|Cr|", f, crm, "", true});
  if (std::isfinite(a.crossover_hz)) pc.vlines.push_back({a.crossover_hz, "", true});

  Panel st;
  st.title = "Step response of the continuous model";
  st.x_label = "time [ms]";
  st.y_label = "y / r";
  st.legend = LegendPlace::kAuto;
  // About five settling times, so the response fills the panel (the analysis simulates longer).
  const double span_s =
      settled ? std::min(a.step.duration_s, 5.0 * a.step.settling_time_s) : a.step.duration_s;
  std::vector<double> tms, ys;
  for (std::size_t i = 0; i < a.step.t_s.size() && a.step.t_s[i] <= span_s * (1.0 + 1e-9); ++i) {
    tms.push_back(a.step.t_s[i] * 1e3);
    ys.push_back(a.step.y[i]);
  }
  st.x_min = 0.0;
  st.x_max = span_s * 1e3;
  st.series = {{"y", tms, ys}};
  st.hlines.push_back({a.step.final_value * 1.02, "+-2 % band", true});
  st.hlines.push_back({a.step.final_value * 0.98, "", true});
  if (settled)
    st.vlines.push_back({a.step.settling_time_s * 1e3,
                         fmt::format("settled (2 %) {:.2f} ms", a.step.settling_time_s * 1e3)});
  fig.panels = {mag, ph, pc, st};

  if (several) {
    // Several gain crossovers (a resonant loop): where L passes -1 decides, and the Nyquist plot
    // shows it. Equal scales on both axes, -1 and the unit circle marked.
    Panel ny;
    ny.title = "Nyquist plot of L (positive frequencies), around -1";
    ny.x_label = "Re L";
    ny.y_label = "Im L";
    ny.legend = LegendPlace::kNone;
    const Rect area = plot_area(Figure{{}, {Panel{}}, 1, fig.panel_width, fig.panel_height, {}}, 0);
    const double half_y = 2.0, half_x = half_y * area.width / area.height;
    ny.x_min = -1.0 - half_x;
    ny.x_max = -1.0 + half_x;
    ny.y_min = -half_y;
    ny.y_max = half_y;
    std::vector<double> cx, cy;
    for (int i = 0; i <= 360; ++i) {
      cx.push_back(std::cos(i * M_PI / 180.0));
      cy.push_back(std::sin(i * M_PI / 180.0));
    }
    ny.series = {{"L(jw)", re, im}, {"|L| = 1", cx, cy, "#7f7f7f", true}};
    ny.markers.push_back({-1.0, 0.0, "-1", "#d62728"});
    for (double x : a.gain_crossovers_hz) {
      const c::Complex L = loop.L(kTwoPi * x);
      ny.markers.push_back({L.real(), L.imag(), fmt::format("{:.0f} Hz", x)});
    }
    fig.panels.push_back(ny);
  }
  return fig;
}

void write_design_plot(const DesignReport& r, const std::string& path) {
  write_svg(design_figure(r), path);
}

namespace {

// What a method's design gives: its JSON groups (README "`nanoloop design`"), the plant and the
// controller.
struct Designed {
  json report;
  c::TransferFunction plant;
  c::TwoDof two_dof;
};

Designed run_design(const ControllerSpec& cs) {
  struct Visit {
    Designed operator()(const c::PidAlphaSpec& spec) const {
      const c::PidAlphaDesign d = c::design_pid_alpha(spec);
      json j;
      j["plant"] = {{"K", spec.plant.K},
                    {"w0_rad_s", spec.plant.w0_rad_s},
                    {"zeta", spec.plant.zeta},
                    {"delay_s", spec.plant.delay_s},
                    {"mass_factor", spec.plant.mass_factor}};
      j["spec"] = {{"fc_hz", spec.fc_hz}, {"alpha", spec.alpha}, {"i_taming_hz", spec.i_taming_hz}};
      j["gains"] = {{"kp", d.kp}, {"ki", d.ki}, {"kd", d.kd}};
      j["corners"] = {{"wi_rad_s", d.wi_rad_s},
                      {"wd_rad_s", d.wd_rad_s},
                      {"wt_rad_s", d.wt_rad_s},
                      {"wti_rad_s", d.wti_rad_s}};
      j["eq9"] = {{"K", d.eq9_gain},
                  {"wz_rad_s", d.wz_rad_s},
                  {"zeta", d.zeta_z},
                  {"wp1_rad_s", d.wp1_rad_s},
                  {"wp2_rad_s", d.wp2_rad_s}};
      j["controller"] = d.controller.to_string();
      return {j, d.plant, d.two_dof()};
    }
    Designed operator()(const c::Pi2dSpec& spec) const {
      const c::Pi2dDesign d = c::design_pi2d(spec);
      const c::Pi2dCoefficients& k = d.coefficients;
      json j;
      j["plant"] = {{"modes", modes_json(spec.modes)}, {"delay_s", spec.delay_s}};
      j["spec"] = {{"radius_ratio", spec.radius_ratio},
                   {"ignore_delay", spec.ignore_delay},
                   {"design_delay_s", spec.ignore_delay ? 0.0 : spec.delay_s}};
      j["coefficients"] = {{"N11", k.N11}, {"N10", k.N10}, {"N21", k.N21},
                           {"N20", k.N20}, {"D21", k.D21}, {"D20", k.D20}};
      j["characteristic"] = {{"K0", d.K[0]}, {"K1", d.K[1]}, {"K2", d.K[2]},
                             {"K3", d.K[3]}, {"K4", d.K[4]}, {"K5", d.K[5]}};
      j["placed_poles"] = poles_json(d.placed_poles);
      j["controller"] = "c1 = " + k.c1().to_string() + ", c2 = " + k.c2().to_string();
      return {j, d.plant, d.two_dof()};
    }
    Designed operator()(const c::DampingInjectionSpec& spec) const {
      const c::DampingInjectionDesign d = c::design_damping_injection(spec);
      json j;
      j["plant"] = {{"mass_kg", spec.mass_kg}};
      j["spec"] = {{"zeta", spec.zeta}, {"A", spec.A}, {"vmax", spec.vmax}, {"emax", spec.emax}};
      j["coefficients"] = {{"B", d.B},
                           {"wm_rad_s", d.wm_rad_s},
                           {"phi_max_deg", d.phi_max_deg},
                           {"kc", d.kc},
                           {"k", d.k},
                           {"b", d.b},
                           {"mc", d.mc}};
      j["controller"] = "C = " + d.C.to_string() + ", F = " + d.F.to_string();
      return {j, d.plant, d.two_dof()};
    }
    Designed operator()(const c::PositiveFeedbackSpec& s) const {
      const c::PositiveFeedbackDesign d = c::design_positive_feedback(s);
      json j;
      j["plant"] = {{"modes", modes_json(s.modes)}, {"delay_s", s.delay_s}};
      j["coefficients"] = {{"kt", s.kt}, {"n1", s.n1}, {"n0", s.n0}, {"d1", s.d1}, {"d0", s.d0}};
      j["controller"] = "Ct = " + d.Ct.to_string() + ", Cd = " + d.Cd.to_string();
      return {j, d.plant, d.two_dof()};
    }
  };
  return std::visit(Visit{}, cs.spec);
}

// --from-model MODEL.json: the model file of `nanoloop identify --save`, checked against the
// kind the method designs from.
ModelFile model_for(const std::string& path, const std::string& method, PlantModelKind wanted) {
  ModelFile m;
  try {
    m = read_model_file(path);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(e.what());
  }
  if (m.kind != wanted)
    throw std::invalid_argument(fmt::format(
        "{}: the model is of kind '{}', but {} designs from a '{}' model (fit one with `nanoloop "
        "identify ... --model {}`)",
        path, to_string(m.kind), method, to_string(wanted),
        wanted == PlantModelKind::kModal ? "modal:N" : to_string(wanted)));
  return m;
}

// The plant parameters of each method: what --from-model supplies (and what is required on the
// command line without it).
bool is_plant_param(std::string_view method, std::string_view key) {
  if (method == "pid-alpha")
    return key == "plant-gain" || key == "plant-w0" || key == "plant-zeta" || key == "delay";
  if (method == "damping-injection") return key == "mass";
  return key == "modes" || key == "delay";  // pi2d, ppf, pvpf
}

// Fills the method's plant from the model file; returns what the report says about it. The
// damping-injection rule has no delay: a mass model's delay is reported, not used.
json apply_model(const std::string& path, std::string_view method, ControllerSpec& cs) {
  json j;
  j["from_model"] = path;
  if (auto* p = std::get_if<c::PidAlphaSpec>(&cs.spec)) {
    const ModelFile m = model_for(path, "pid-alpha", PlantModelKind::kSecondOrder);
    p->plant.K = m.plant_gain;
    p->plant.w0_rad_s = m.plant_w0;
    p->plant.zeta = m.plant_zeta;
    p->plant.delay_s = m.delay;
  } else if (auto* d = std::get_if<c::DampingInjectionSpec>(&cs.spec)) {
    const ModelFile m = model_for(path, "damping-injection", PlantModelKind::kMass);
    d->mass_kg = m.mass;
    j["model_delay_unused_s"] = m.delay;
  } else {
    const ModelFile m = model_for(path, std::string(method), PlantModelKind::kModal);
    std::vector<c::Mode> modes;
    for (const auto& r : m.modes) modes.push_back({r[0], r[1], r[2]});
    if (auto* q = std::get_if<c::Pi2dSpec>(&cs.spec)) {
      q->modes = modes;
      q->delay_s = m.delay;
    } else if (auto* f = std::get_if<c::PositiveFeedbackSpec>(&cs.spec)) {
      f->modes = modes;
      f->delay_s = m.delay;
    }
  }
  return j;
}
}  // namespace

void add_design_command(CLI::App& app) {
  CLI::App* design = app.add_subcommand(
      "design", "design a controller from the papers' rules and analyse the loop");
  design->require_subcommand(1);

  // One subcommand per method of the parameter table (controller_params.hpp): its flags are the
  // table's rows, with their help, unit and required-ness; the values are checked against the
  // table's constraints as the config file and tune check them.
  for (const ControllerMethod& m : controller_methods()) {
    struct Args {
      ControllerSpec spec;
      std::map<std::string_view, std::vector<std::string>> lists;  // --mode, --pole as given
      std::string from_model;
      std::vector<const CLI::Option*> plant;  // required unless --from-model
    };
    auto args = std::make_shared<Args>(Args{m.make(), {}, {}, {}});
    auto common = std::make_shared<Common>();
    CLI::App* sub = design->add_subcommand(std::string(m.name), std::string(m.summary));
    CLI::Option* from_model = sub->add_option(
        "--from-model", args->from_model,
        "take the plant from a model file (`nanoloop identify --save`) instead of the plant flags");
    for (const ControllerParam& p : m.params) {
      const std::string flag = "--" + std::string(p.flag);
      CLI::Option* o = nullptr;
      switch (p.kind) {
        case ParamKind::kNumber:
          o = sub->add_option(flag, *std::get<double*>(p.ref(args->spec)), help_text(p));
          break;
        case ParamKind::kFlag:
          o = sub->add_flag(flag, *std::get<bool*>(p.ref(args->spec)), help_text(p));
          break;
        case ParamKind::kModes:
        case ParamKind::kPoles:
          o = sub->add_option(flag, args->lists[p.key], help_text(p))
                  ->take_all()
                  ->allow_extra_args(false);
          break;
      }
      if (is_plant_param(m.name, p.key)) {
        from_model->excludes(o);
        if (p.required) args->plant.push_back(o);
      } else if (p.required) {
        o->required();
      }
    }
    add_common(sub, *common);
    sub->callback([args, common, &m] {
      guarded([&] {
        ControllerSpec spec = args->spec;
        json model;
        if (args->from_model.empty()) {
          for (const CLI::Option* o : args->plant)
            if (o->count() == 0 && o->get_name() != "--mode")
              throw std::invalid_argument(
                  fmt::format("{} is required (or --from-model MODEL.json)", o->get_name()));
        } else {
          model = apply_model(args->from_model, m.name, spec);
        }
        for (const ControllerParam& p : m.params) {
          const ParamRef ref = p.ref(spec);
          if (p.kind == ParamKind::kNumber && !satisfies(p.constraint, *std::get<double*>(ref)))
            throw std::invalid_argument(fmt::format("--{} {} is not allowed ({})", p.flag,
                                                    *std::get<double*>(ref),
                                                    allowed_text(p.constraint)));
          if (p.kind == ParamKind::kModes) {
            std::vector<c::Mode>& modes = *std::get<std::vector<c::Mode>*>(ref);
            for (const std::string& t : args->lists[p.key]) {
              const auto v = parse_list(t, fmt::format("--{} SIGMA2,A1,W2", p.flag), 3);
              modes.push_back({v[0], v[1], v[2]});
            }
            if (modes.empty())
              throw std::invalid_argument(
                  fmt::format("--{} SIGMA2,A1,W2 is required (at least the design mode), or "
                              "--from-model MODEL.json",
                              p.flag));
          }
          if (p.kind == ParamKind::kPoles) {
            for (const std::string& t : args->lists[p.key]) {
              const auto v = parse_list(t, fmt::format("--{} RE,IM", p.flag), 2);
              std::get<std::vector<c::Complex>*>(ref)->emplace_back(v[0], v[1]);
            }
          }
        }
        Designed d = run_design(spec);
        if (!model.is_null()) d.report.update(model);
        finish(std::string(m.name), d.report, d.plant, d.two_dof, *common);
      });
    });
  }
}

}  // namespace nanoloop::daemon
