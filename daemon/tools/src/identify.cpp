// record -> FRF -> fit -> JSON / CSV / Bode plot / model file (identify.hpp).
#include "nanoloop/daemon/identify.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <stdexcept>

#include "nanoloop/daemon/json_number.hpp"

namespace nanoloop::daemon {

namespace id = controllers::ident;
using nlohmann::json;

namespace {

/// The fit's weighting as `identify --json` and the text say it.
std::string weighting_name(const id::FitResult& f) {
  switch (f.weighting) {
    case id::Weighting::kMeasured:
      return "measured";
    case id::Weighting::kPooled:
      return fmt::format("measured, pooled over {} lines", f.weights_pooled_over);
    case id::Weighting::kRelative:
    case id::Weighting::kAuto:
      break;
  }
  return "relative";
}
constexpr double kPi = std::numbers::pi;
constexpr double kDeg = 180.0 / kPi;

double db(std::complex<double> h) { return 20.0 * std::log10(std::abs(h)); }

// Unwrapped phase in degrees along a list of responses.
std::vector<double> phase_deg(const std::vector<std::complex<double>>& h) {
  std::vector<double> out;
  double prev = 0.0;
  for (std::size_t i = 0; i < h.size(); ++i) {
    double p = std::arg(h[i]) * kDeg;
    if (i > 0) {
      while (p - prev > 180.0) p -= 360.0;
      while (p - prev < -180.0) p += 360.0;
    }
    out.push_back(p);
    prev = p;
  }
  return out;
}

ModelFile model_of(const id::FitResult& fit, const IdentifyOptions& opt, double rate_hz) {
  ModelFile m;
  m.axis = opt.axis;
  m.rate_hz = rate_hz;
  m.input_unit = opt.units.output_unit;
  m.output_unit = opt.units.unit;
  m.delay = fit.delay_s;
  m.delay_includes_hold = true;
  const auto std_of = [&](const std::string& name) {
    for (const id::Parameter& p : fit.parameters)
      if (p.name == name) return p.std_error;
    return std::nan("");
  };
  m.delay_std = std_of("delay_s");
  switch (fit.kind) {
    case id::ModelKind::kSecondOrder:
      m.kind = PlantModelKind::kSecondOrder;
      m.plant_gain = fit.second_order.K;
      m.plant_w0 = fit.second_order.w0_rad_s;
      m.plant_zeta = fit.second_order.zeta;
      m.plant_gain_std = std_of("K");
      m.plant_w0_std = std_of("w0_rad_s");
      m.plant_zeta_std = std_of("zeta");
      break;
    case id::ModelKind::kModal:
      m.kind = PlantModelKind::kModal;
      for (std::size_t i = 0; i < fit.modes.size(); ++i) {
        const std::string k = std::to_string(i + 1);
        m.modes.push_back({fit.modes[i].sigma2, fit.modes[i].a1, fit.modes[i].w2});
        m.modes_std.push_back({std_of("sigma2_" + k), std_of("a1_" + k), std_of("w2_" + k)});
      }
      break;
    case id::ModelKind::kMass:
      m.kind = PlantModelKind::kMass;
      m.mass = fit.mass_kg;
      m.mass_std = std_of("mass_kg");
      break;
  }
  return m;
}

json frf_json(const id::Frf& f, bool with_std) {
  json freq = json::array(), re = json::array(), im = json::array();
  json sre = json::array(), sim = json::array(), coh = json::array();
  for (const id::FrfLine& l : f.lines) {
    freq.push_back(l.freq_hz);
    re.push_back(l.value.real());
    im.push_back(l.value.imag());
    sre.push_back(json_number(l.std.real()));
    sim.push_back(json_number(l.std.imag()));
    coh.push_back(json_number(l.coherence_y));
  }
  json j = {{"freq_hz", freq}, {"re", re}, {"im", im}};
  if (with_std) {
    j["std_re"] = sre;
    j["std_im"] = sim;
    j["coherence"] = coh;
  }
  return j;
}
}  // namespace

ModelChoice parse_model_choice(const std::string& text) {
  ModelChoice c;
  if (text == "second-order") return c;
  if (text == "mass") {
    c.kind = PlantModelKind::kMass;
    return c;
  }
  if (text.rfind("modal:", 0) == 0) {
    const std::string n = text.substr(6);
    int v = 0;
    const auto [end, ec] = std::from_chars(n.data(), n.data() + n.size(), v);
    if (ec == std::errc() && end == n.data() + n.size() && v >= 1 && v <= 20) {
      c.kind = PlantModelKind::kModal;
      c.modes = v;
      return c;
    }
    throw std::invalid_argument(
        fmt::format("--model \"{}\": the number of modes \"{}\" is not an integer 1..20", text, n));
  }
  throw std::invalid_argument(
      fmt::format("--model \"{}\" is not one of second-order, modal:N (N modes), mass", text));
}

IdentifyResult analyse_identification(const ExcitationPlan& plan, const IdentRecord& rec,
                                      const IdentifyOptions& opt) {
  const std::size_t n = rec.d.size();
  if (rec.u.size() != n || rec.y.size() != n || (!rec.valid.empty() && rec.valid.size() != n))
    throw std::invalid_argument(
        fmt::format("the record's d, u, y and valid have different lengths ({}, {}, {}, {})", n,
                    rec.u.size(), rec.y.size(), rec.valid.size()));
  if (!(rec.rate_hz > 0.0) || std::abs(rec.rate_hz - plan.rate_hz) > 1e-9 * plan.rate_hz)
    throw std::invalid_argument(fmt::format("the record's rate {} Hz is not the excitation's {} Hz",
                                            rec.rate_hz, plan.rate_hz));
  IdentifyResult r;
  r.axis = opt.axis;
  r.rate_hz = rec.rate_hz;
  r.point = opt.point;
  r.spec = plan.spec;
  r.description = plan.describe();
  r.seconds = static_cast<double>(n) / rec.rate_hz;
  r.units = opt.units;
  r.source = opt.source;
  for (std::uint8_t v : rec.valid) r.invalid_samples += v == 0 ? 1U : 0U;
  id::SampleValidity validity;
  validity.mask = rec.valid;

  switch (plan.source) {
    case ExcitationSource::kTable:
    case ExcitationSource::kPrbs: {
      id::PeriodicOptions po;
      po.sample_rate_hz = rec.rate_hz;
      po.period_samples = static_cast<int>(plan.period_samples);
      po.bins = plan.bins;
      po.transient_periods = plan.transient_periods;
      po.validity = validity;
      r.periods_total = static_cast<int>(n / static_cast<std::size_t>(plan.period_samples));
      r.periods_transient = std::min(plan.transient_periods, r.periods_total);
      if (r.periods_total <= plan.transient_periods)
        throw std::invalid_argument(
            fmt::format("identify: the record holds {} whole period(s) of {} samples; {} are "
                        "discarded as transient, none is left",
                        r.periods_total, plan.period_samples, plan.transient_periods));
      try {
        if (opt.point == ExcitationPoint::kPlantInput) {
          r.loop = id::estimate_closed_loop(rec.d, rec.u, rec.y, po);
          r.plant = r.loop->plant;
        } else {
          r.plant = id::estimate_periodic(rec.d, rec.u, rec.y, po);
        }
      } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(
            fmt::format("no usable period ({} invalid samples): {}", r.invalid_samples, e.what()));
      }
      r.periods_used = r.plant.averages;
      r.periods_rejected = r.plant.excluded;
      break;
    }
    case ExcitationSource::kSteppedSine:
      r.period_name = "frequencies";
      r.plant = id::estimate_stepped_sine(rec.d, rec.u, rec.y, plan.stepped, validity);
      r.periods_total = static_cast<int>(plan.stepped.steps.size());
      r.periods_used = static_cast<int>(r.plant.lines.size());
      r.periods_rejected = r.plant.excluded;
      break;
    case ExcitationSource::kLogChirp: {
      r.period_name = "segments";
      id::WelchOptions wo;
      wo.sample_rate_hz = rec.rate_hz;
      wo.segment_samples = plan.segment_samples;
      wo.validity = validity;
      r.plant = id::estimate_h1(rec.d, rec.u, rec.y, wo);
      // Only the swept band carries the excitation; outside it H1 divides noise by noise.
      const double fa = plan.chirp.frequency_hz(0, rec.rate_hz),
                   fb = plan.chirp.frequency_hz(plan.chirp.samples, rec.rate_hz);
      std::erase_if(r.plant.lines, [&](const id::FrfLine& l) {
        return l.freq_hz < std::min(fa, fb) || l.freq_hz > std::max(fa, fb);
      });
      const long L = plan.segment_samples;
      r.periods_total = static_cast<long>(n) >= L
                            ? static_cast<int>((static_cast<long>(n) - L) / (L / 2) + 1)
                            : 0;
      r.periods_used = r.plant.averages;
      r.periods_rejected = r.plant.excluded;
      break;
    }
    case ExcitationSource::kNone:
      throw std::invalid_argument("no excitation");
  }
  if (r.plant.lines.empty()) throw std::invalid_argument("the estimate has no line");

  id::FitOptions fo;
  fo.f_min_hz = opt.fit_f_min_hz;
  fo.f_max_hz = opt.fit_f_max_hz;
  std::size_t in_range = 0;
  for (const id::FrfLine& l : r.plant.lines)
    in_range += l.freq_hz >= fo.f_min_hz && l.freq_hz <= fo.f_max_hz ? 1U : 0U;
  fo.validation_every = in_range >= 20 ? opt.validation_every : 0;
  // A sweep's H1 std per line comes from segments that mostly did not see the line's frequency
  // (the sweep passed it in one or two of them): too unreliable to weight by; relative error.
  if (plan.source == ExcitationSource::kLogChirp) fo.weighting = id::Weighting::kRelative;
  // A dense estimate (PRBS, chirp: thousands of uniform bins) is fitted on at most max_fit_lines of
  // its lines, the ones nearest to log-spaced frequencies over the range: the fit's cost grows with
  // the lines, its information on a smooth response much less.
  // Lines whose coherence says the noise dominates (SNR < 1 at 0.5) stay out of the fit.
  id::Frf fitted = r.plant;
  std::erase_if(fitted.lines, [&](const id::FrfLine& l) {
    return std::isfinite(l.coherence_y) && l.coherence_y < opt.min_fit_coherence;
  });
  in_range = 0;
  for (const id::FrfLine& l : fitted.lines)
    in_range += l.freq_hz >= fo.f_min_hz && l.freq_hz <= fo.f_max_hz ? 1U : 0U;
  if (in_range == 0)
    throw std::invalid_argument(
        fmt::format("no line in the fit range {} .. {} Hz has a coherence of {} or more",
                    fo.f_min_hz, fo.f_max_hz, opt.min_fit_coherence));
  const bool dense =
      plan.source == ExcitationSource::kPrbs || plan.source == ExcitationSource::kLogChirp;
  if (dense && opt.max_fit_lines > 0 && in_range > opt.max_fit_lines) {
    std::vector<id::FrfLine> lines;
    for (const id::FrfLine& l : fitted.lines)
      if (l.freq_hz >= fo.f_min_hz && l.freq_hz <= fo.f_max_hz) lines.push_back(l);
    const double lo = lines.front().freq_hz, hi = lines.back().freq_hz;
    std::vector<id::FrfLine> keep;
    std::size_t j = 0;
    for (std::size_t k = 0; k < opt.max_fit_lines; ++k) {
      const double target = lo * std::pow(hi / lo, static_cast<double>(k) /
                                                       static_cast<double>(opt.max_fit_lines - 1));
      while (j + 1 < lines.size() &&
             std::abs(lines[j + 1].freq_hz - target) <= std::abs(lines[j].freq_hz - target))
        ++j;
      if (keep.empty() || keep.back().freq_hz != lines[j].freq_hz) keep.push_back(lines[j]);
    }
    fitted.lines = std::move(keep);
  }
  try {
    switch (opt.model.kind) {
      case PlantModelKind::kSecondOrder:
        r.fit = id::fit_second_order(fitted, fo);
        break;
      case PlantModelKind::kModal:
        r.fit = id::fit_modal(fitted, opt.model.modes, fo);
        break;
      case PlantModelKind::kMass:
        r.fit = id::fit_mass(fitted, fo);
        break;
    }
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(fmt::format("the {} fit: {}", to_string(opt.model.kind), e.what()));
  }
  r.model = model_of(r.fit, opt, rec.rate_hz);
  return r;
}

json identify_json(const IdentifyResult& r) {
  json model = to_json(r.model);
  json frf = frf_json(r.plant, true);
  {
    json abs_std = json::array(), arg_std = json::array();
    for (const id::FrfLine& l : r.plant.lines) {
      abs_std.push_back(json_number(l.abs_std));
      arg_std.push_back(json_number(l.arg_std_rad * kDeg));
    }
    frf["abs_std"] = abs_std;
    frf["arg_std_deg"] = arg_std;
    frf["averages"] = r.plant.averages;
    frf["estimate"] = "P = S_yd / S_ud (from the injected d)";
  }
  json fit = {{"rms_error_db", json_number(r.fit.rms_error_db)},
              {"max_phase_error_deg", json_number(r.fit.max_phase_error_deg)},
              {"validation_rms_db", json_number(r.fit.validation_rms_db)},
              {"validation_max_phase_error_deg", json_number(r.fit.validation_max_phase_error_deg)},
              {"validation_lines", r.fit.validation_lines},
              {"fitted_lines", r.fit.fitted_lines},
              {"chi2_reduced", json_number(r.fit.chi2_reduced)},
              {"weighting", weighting_name(r.fit)},
              {"status", r.fit.status}};
  json residual = json::array();
  for (const id::LineResidual& l : r.fit.residuals)
    residual.push_back({{"freq_hz", l.freq_hz},
                        {"error_db", l.error_db},
                        {"phase_error_deg", l.phase_error_deg},
                        {"held_out", l.held_out}});
  fit["residual"] = residual;
  if (r.fit.kind == id::ModelKind::kModal) {
    json modes = json::array();
    for (const id::ModeEstimate& e : r.fit.mode_estimates)
      modes.push_back({{"f_hz", e.f_hz},
                       {"f_std_hz", json_number(e.f_std_hz)},
                       {"zeta", e.zeta},
                       {"zeta_std", json_number(e.zeta_std)}});
    fit["modes"] = modes;
  }
  json rejected = json::array();
  for (int p : r.periods_rejected) rejected.push_back(p);
  json excitation = {{"spec", r.spec},
                     {"description", r.description},
                     {"point", std::string(to_string(r.point))},
                     {"seconds", r.seconds},
                     {"unit", r.period_name},
                     {"periods_total", r.periods_total},
                     {"periods_transient", r.periods_transient},
                     {"periods_used", r.periods_used},
                     {"periods_rejected", rejected},
                     {"invalid_samples", r.invalid_samples}};
  json out = {{"axis", r.axis}, {"rate_hz", r.rate_hz}, {"model", model},
              {"frf", frf},     {"fit", fit},           {"excitation", excitation}};
  out["units"] = {{"input", r.units.output_unit}, {"output", r.units.unit}};
  if (r.loop) {
    json loop = {{"freq_hz", json::array()}};
    for (const id::FrfLine& l : r.loop->loop_gain.lines) loop["freq_hz"].push_back(l.freq_hz);
    loop["L"] = frf_json(r.loop->loop_gain, false);
    loop["S"] = frf_json(r.loop->sensitivity, false);
    loop["T"] = frf_json(r.loop->complementary, false);
    for (const char* k : {"L", "S", "T"}) loop[k].erase("freq_hz");
    out["loop"] = loop;
  }
  return out;
}

std::vector<std::string> identify_text(const IdentifyResult& r) {
  std::vector<std::string> out;
  const std::string in = r.units.output_unit.empty() ? "input" : r.units.output_unit;
  const std::string o = r.units.unit.empty() ? "output" : r.units.unit;
  out.push_back(fmt::format("axis {}: excitation at the {} for {:.6g} s at {} Hz", r.axis,
                            to_string(r.point), r.seconds, r.rate_hz));
  out.push_back("  " + r.description);
  const std::string rej = fmt::format("{}", fmt::join(r.periods_rejected, ", "));
  out.push_back(
      fmt::format("  {} {} used of {} ({} transient, {} rejected for invalid samples{}{})",
                  r.periods_used, r.period_name, r.periods_total, r.periods_transient,
                  r.periods_rejected.size(), rej.empty() ? "" : ": ", rej));
  const ModelFile& m = r.model;
  switch (m.kind) {
    case PlantModelKind::kSecondOrder:
      out.push_back(fmt::format(
          "  second order: plant-gain {:.6g} +- {:.2g}, plant-w0 {:.6g} +- {:.2g} rad/s "
          "({:.6g} Hz), plant-zeta {:.5g} +- {:.2g}  ({}/{})",
          m.plant_gain, m.plant_gain_std, m.plant_w0, m.plant_w0_std, m.plant_w0 / (2 * kPi),
          m.plant_zeta, m.plant_zeta_std, o, in));
      break;
    case PlantModelKind::kModal:
      for (std::size_t i = 0; i < m.modes.size(); ++i) {
        const auto& e = r.fit.mode_estimates[i];
        out.push_back(fmt::format(
            "  mode {}: [sigma2, a1, w2] = [{:.6g}, {:.6g}, {:.6g}]  ({:.6g} Hz, zeta {:.3g}, "
            "sigma2 +- {:.2g})",
            i + 1, m.modes[i][0], m.modes[i][1], m.modes[i][2], e.f_hz, e.zeta, m.modes_std[i][0]));
      }
      break;
    case PlantModelKind::kMass:
      out.push_back(fmt::format("  mass {:.6g} +- {:.2g}", m.mass, m.mass_std));
      break;
  }
  out.push_back(fmt::format(
      "  delay {:.4g} us +- {:.2g} us (the plant's dead time plus the hold's T/2 = {:.4g} us)",
      m.delay * 1e6, m.delay_std * 1e6, 0.5e6 / r.rate_hz));
  out.push_back(fmt::format(
      "  fit: rms error {:.3f} dB, max phase error {:.2f} deg over {} lines; validation {:.3f} dB "
      "over {} held-out lines",
      r.fit.rms_error_db, r.fit.max_phase_error_deg, r.fit.fitted_lines, r.fit.validation_rms_db,
      r.fit.validation_lines));
  return out;
}

void write_frf_csv(const IdentifyResult& r, const std::string& path) {
  const bool to_stdout = path == "-";
  std::FILE* f = to_stdout ? stdout : std::fopen(path.c_str(), "w");
  if (f == nullptr)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
  std::string header =
      "freq_hz,re,im,std_re,std_im,mag_db,phase_deg,coherence,model_re,model_im,fitted,held_out";
  if (r.loop) header += ",L_re,L_im,S_re,S_im,T_re,T_im";
  std::fprintf(f, "%s\n", header.c_str());
  std::fprintf(f, "# %s: axis %s, %s at the %s, %.17g Hz, %.6g s\n", r.source.c_str(),
               r.axis.c_str(), r.description.c_str(), std::string(to_string(r.point)).c_str(),
               r.rate_hz, r.seconds);
  std::fprintf(f,
               "# re, im: the plant P = S_yd / S_ud [%s/%s]; std_*: standard deviation of re and "
               "im; model_*: the "
               "fitted %s model (delay %.6g s, the hold's T/2 included); fitted, held_out: the "
               "line was fitted, or "
               "held out for validation (neither: thinned out of the fit)\n",
               r.units.unit.c_str(), r.units.output_unit.c_str(), to_string(r.model.kind).c_str(),
               r.model.delay);
  std::vector<std::complex<double>> h;
  for (const id::FrfLine& l : r.plant.lines) h.push_back(l.value);
  const std::vector<double> ph = phase_deg(h);
  for (std::size_t i = 0; i < r.plant.lines.size(); ++i) {
    const id::FrfLine& l = r.plant.lines[i];
    const std::complex<double> m = r.fit.response(2 * kPi * l.freq_hz);
    bool held = false, fitted = false;
    for (const id::LineResidual& res : r.fit.residuals) {
      if (res.freq_hz != l.freq_hz) continue;
      held = res.held_out;
      fitted = !res.held_out;
    }
    std::fprintf(f, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d", l.freq_hz,
                 l.value.real(), l.value.imag(), l.std.real(), l.std.imag(), db(l.value), ph[i],
                 l.coherence_y, m.real(), m.imag(), fitted ? 1 : 0, held ? 1 : 0);
    if (r.loop && i < r.loop->loop_gain.lines.size()) {
      const auto& L = r.loop->loop_gain.lines[i].value;
      const auto& S = r.loop->sensitivity.lines[i].value;
      const auto& T = r.loop->complementary.lines[i].value;
      std::fprintf(f, ",%.17g,%.17g,%.17g,%.17g,%.17g,%.17g", L.real(), L.imag(), S.real(),
                   S.imag(), T.real(), T.imag());
    }
    std::fprintf(f, "\n");
  }
  if (to_stdout ? std::fflush(f) != 0 || std::ferror(f) != 0 : std::fclose(f) != 0)
    throw std::runtime_error(fmt::format(
        "cannot write {}: {}", to_stdout ? "standard output" : path, std::strerror(errno)));
}

Figure bode_figure(const IdentifyResult& r, const std::string& title) {
  Figure fig;
  fig.title = title;
  fig.panel_width = 900;
  fig.panel_height = 300;
  for (const std::string& line : identify_text(r)) fig.notes.push_back(line);
  std::vector<double> f, mag, mag_hi, mag_lo, fm, mmag, err_db, err_deg, fres;
  std::vector<std::complex<double>> h, hm;
  for (const id::FrfLine& l : r.plant.lines) {
    f.push_back(l.freq_hz);
    h.push_back(l.value);
    mag.push_back(db(l.value));
    const double a = std::abs(l.value);
    const double s = std::isfinite(l.abs_std) ? 2.0 * l.abs_std : 0.0;
    mag_hi.push_back(20.0 * std::log10(a + s));
    mag_lo.push_back(a > s ? 20.0 * std::log10(a - s) : mag.back() - 20.0);
  }
  // The model on a dense log grid over the measured range.
  const double f0 = f.front(), f1 = f.back();
  for (int i = 0; i <= 400; ++i) {
    const double fi = f0 * std::pow(f1 / f0, i / 400.0);
    fm.push_back(fi);
    hm.push_back(r.fit.response(2 * kPi * fi));
    mmag.push_back(db(hm.back()));
  }
  std::vector<double> ph = phase_deg(h), phm = phase_deg(hm);
  // Start both phases on the same branch.
  const double shift = 360.0 * std::round((ph.front() - phm.front()) / 360.0);
  for (double& p : phm) p += shift;
  std::vector<double> ph_hi, ph_lo;
  for (std::size_t i = 0; i < r.plant.lines.size(); ++i) {
    const double s = std::isfinite(r.plant.lines[i].arg_std_rad)
                         ? 2.0 * r.plant.lines[i].arg_std_rad * kDeg
                         : 0.0;
    ph_hi.push_back(ph[i] + s);
    ph_lo.push_back(ph[i] - s);
  }
  for (const id::LineResidual& l : r.fit.residuals) {
    fres.push_back(l.freq_hz);
    err_db.push_back(l.error_db);
    err_deg.push_back(l.phase_error_deg);
  }
  const std::string unit = r.units.unit.empty() || r.units.output_unit.empty()
                               ? std::string()
                               : fmt::format(" [dB {}/{}]", r.units.unit, r.units.output_unit);
  Panel pm;
  pm.title = fmt::format("axis {}: plant magnitude, measured (+-2 std) and fitted", r.axis);
  pm.x_label = "frequency [Hz]";
  pm.y_label = "magnitude" + unit;
  pm.log_x = true;
  pm.series = {{"measured", f, mag, "#1f77b4"},
               {"+-2 std", f, mag_hi, "#9ecae1", true},
               {"", f, mag_lo, "#9ecae1", true},
               {"fitted " + to_string(r.model.kind), fm, mmag, "#d62728"}};
  Panel pp;
  pp.title = fmt::format("axis {}: plant phase", r.axis);
  pp.x_label = "frequency [Hz]";
  pp.y_label = "phase [deg]";
  pp.log_x = true;
  pp.y_plain = true;
  pp.series = {{"measured", f, ph, "#1f77b4"},
               {"+-2 std", f, ph_hi, "#9ecae1", true},
               {"", f, ph_lo, "#9ecae1", true},
               {"fitted", fm, phm, "#d62728"}};
  Panel pr;
  pr.title = "residual: model / measured";
  pr.x_label = "frequency [Hz]";
  pr.y_label = "error [dB] and [deg]";
  pr.log_x = true;
  pr.series = {{"magnitude [dB]", fres, err_db, "#2ca02c"},
               {"phase [deg]", fres, err_deg, "#ff7f0e"}};
  pr.hlines = {{0.0, "", true}};
  fig.panels = {pm, pp, pr};
  for (Panel& p : fig.panels) p.legend = LegendPlace::kAuto;
  return fig;
}

void write_bode_plot(const IdentifyResult& r, const std::string& path, const std::string& title) {
  write_svg(bode_figure(r, title), path);
}

}  // namespace nanoloop::daemon
