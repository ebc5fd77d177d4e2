// The design-time side of the identification excitation: the SPEC parser and the plan
// (excitation_spec.hpp). Throws std::invalid_argument; nothing here runs on the RT thread.
#include "nanoloop/daemon/excitation_spec.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <optional>
#include <ranges>
#include <stdexcept>
#include <string_view>

namespace nanoloop::daemon {
namespace id = controllers::ident;

namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

std::vector<std::string_view> split(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t p = s.find(sep, start);
    out.push_back(
        s.substr(start, p == std::string_view::npos ? std::string_view::npos : p - start));
    if (p == std::string_view::npos) break;
    start = p + 1;
  }
  return out;
}

struct KeyDoc {
  std::string_view key;
  std::string_view meaning;
};

struct KindDoc {
  ExcitationSource source;
  std::string_view name;
  std::string_view usage;
  std::vector<KeyDoc> keys;
};

const std::vector<KindDoc>& kinds() {
  static const std::vector<KindDoc> k = {
      {ExcitationSource::kTable,
       "multisine",
       "multisine:f-min=HZ,f-max=HZ,lines=L,amplitude=PEAK|rms=RMS,periods=P,period-s=S[,transient="
       "1][,phase="
       "schroeder|random|zero][,seed=1][,dense=HZ-HZ;...]",
       {{"f-min", "lowest line in Hz, > 0"},
        {"f-max", "highest line in Hz, > f-min and < rate/2"},
        {"lines", "number of log-spaced lines, an integer >= 1"},
        {"amplitude", "peak of d, > 0, in the channel's unit"},
        {"rms", "rms of d (instead of amplitude), > 0"},
        {"periods", "periods played, an integer > transient"},
        {"period-s", "one period in s (the line spacing is 1/period-s)"},
        {"transient", "periods discarded at the start, an integer >= 0 (default 1)"},
        {"phase", "schroeder, random or zero (default schroeder)"},
        {"seed", "seed of the random phases, an integer >= 0 (default 1)"},
        {"dense", "bands HZ-HZ separated by ';' in which every bin is excited"}}},
      {ExcitationSource::kSteppedSine,
       "stepped-sine",
       "stepped-sine:f=HZ;HZ;...|f-min=HZ,f-max=HZ,lines=L,amplitude=PEAK[,settle-cycles=10][,"
       "measure-cycles=10]["
       ",blocks=4]",
       {{"f", "the frequencies in Hz, separated by ';', each > 0 and < rate/2"},
        {"f-min", "lowest frequency in Hz (with f-max and lines, instead of f)"},
        {"f-max", "highest frequency in Hz"},
        {"lines", "number of log-spaced frequencies, an integer >= 1"},
        {"amplitude", "peak of the sine, > 0, in the channel's unit"},
        {"settle-cycles", "periods of each sine before measuring, an integer >= 0 (default 10)"},
        {"measure-cycles",
         "periods of the sine in one measured block, an integer >= 1 (default 10)"},
        {"blocks", "measured blocks per frequency, an integer >= 1 (default 4; >= 2 for a std)"}}},
      {ExcitationSource::kLogChirp,
       "chirp",
       "chirp:f0=HZ,f1=HZ,duration=S,amplitude=PEAK[,segment-s=duration/4]",
       {{"f0", "start frequency in Hz, > 0"},
        {"f1", "end frequency in Hz, > 0, != f0, < rate/2"},
        {"duration", "sweep time in s, > 0"},
        {"amplitude", "peak of d, > 0, in the channel's unit"},
        {"segment-s",
         "Welch segment in s (line spacing 1/segment-s), <= duration (default duration/4)"}}},
      {ExcitationSource::kPrbs,
       "prbs",
       "prbs:order=N,amplitude=A,periods=P[,divider=1][,transient=1][,f-min=HZ][,f-max=HZ]",
       {{"order", "register length, an integer 2..24: period 2^order - 1 bits"},
        {"amplitude", "d = +A or -A, A > 0, in the channel's unit"},
        {"periods", "periods played, an integer > transient"},
        {"divider", "samples per bit, an integer >= 1 (default 1)"},
        {"transient", "periods discarded at the start, an integer >= 0 (default 1)"},
        {"f-min", "lowest bin analysed in Hz (default: the first)"},
        {"f-max", "highest bin analysed in Hz (default 0.4 rate/divider)"}}},
  };
  return k;
}

std::string kind_list() {
  return fmt::format("{}", fmt::join(kinds() | std::views::transform(&KindDoc::name), ", "));
}

std::string key_list(const KindDoc& k) {
  return fmt::format("{}", fmt::join(k.keys | std::views::transform(&KeyDoc::key), ", "));
}

class Fields {
 public:
  Fields(std::string spec, const KindDoc& kind) : spec_(std::move(spec)), kind_(kind) {}

  [[noreturn]] void fail(const std::string& what) const {
    throw std::invalid_argument(fmt::format("excitation \"{}\": {}", spec_, what));
  }
  [[nodiscard]] std::string_view meaning(std::string_view key) const {
    for (const KeyDoc& d : kind_.keys)
      if (d.key == key) return d.meaning;
    return "";
  }
  void add(std::string_view key, std::string_view value) {
    if (meaning(key).empty())
      fail(fmt::format("unknown key \"{}\" for {}; its keys are {}", key, kind_.name,
                       key_list(kind_)));
    if (values_.count(std::string(key)) != 0U)
      fail(fmt::format("duplicate key \"{}\"; give each key once", key));
    values_[std::string(key)] = std::string(value);
  }
  [[nodiscard]] bool has(std::string_view key) const {
    return values_.count(std::string(key)) != 0U;
  }
  [[nodiscard]] const std::string& text(std::string_view key) const {
    return values_.at(std::string(key));
  }

  [[nodiscard]] double number_of(std::string_view key, std::string_view text) const {
    std::string_view t = trim(text);
    const std::string_view shown = t;
    if (t.size() > 1 && t.front() == '+') t.remove_prefix(1);
    double v = 0.0;
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    if (t.empty() || end != t.data() + t.size() || ec != std::errc() || !std::isfinite(v))
      fail(fmt::format("value \"{}\" of key \"{}\" is not a finite number; expected {}", shown, key,
                       meaning(key)));
    return v;
  }
  [[nodiscard]] double number(std::string_view key) const {
    if (!has(key))
      fail(fmt::format("missing key \"{}\" ({}); write {}", key, meaning(key), kind_.usage));
    return number_of(key, text(key));
  }
  [[nodiscard]] double number(std::string_view key, double fallback) const {
    return has(key) ? number_of(key, text(key)) : fallback;
  }
  [[nodiscard]] double positive(std::string_view key) const {
    const double v = number(key);
    if (!(v > 0.0))
      fail(
          fmt::format("key \"{}\" = {} is not allowed; expected {}", key, text(key), meaning(key)));
    return v;
  }
  [[nodiscard]] long integer(std::string_view key, long min, long max) const {
    if (!has(key))
      fail(fmt::format("missing key \"{}\" ({}); write {}", key, meaning(key), kind_.usage));
    return integer_of(key, min, max);
  }
  [[nodiscard]] long integer(std::string_view key, long fallback, long min, long max) const {
    return has(key) ? integer_of(key, min, max) : fallback;
  }
  void check(bool ok, std::string_view key, const std::string& why) const {
    if (!ok)
      fail(fmt::format("key \"{}\" = {} is not allowed: {}", key, has(key) ? text(key) : "?", why));
  }

 private:
  [[nodiscard]] long integer_of(std::string_view key, long min, long max) const {
    std::string_view t = trim(text(key));
    if (t.size() > 1 && t.front() == '+') t.remove_prefix(1);
    long v = 0;
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    if (t.empty() || end != t.data() + t.size() || ec != std::errc())
      fail(fmt::format("value \"{}\" of key \"{}\" is not an integer; expected {}", text(key), key,
                       meaning(key)));
    if (v < min || v > max)
      fail(fmt::format("key \"{}\" = {} is out of range; expected {}", key, v, meaning(key)));
    return v;
  }

  std::string spec_;
  const KindDoc& kind_;
  std::map<std::string, std::string> values_;
};

// The ident library's own validation message, prefixed with the spec.
template <class F>
auto designed(const Fields& f, F&& design) {
  try {
    return design();
  } catch (const std::invalid_argument& e) {
    f.fail(e.what());
  }
}

std::vector<double> log_spaced(double f_min, double f_max, long n) {
  std::vector<double> out;
  for (long j = 0; j < n; ++j)
    out.push_back(n == 1 ? f_min
                         : f_min * std::pow(f_max / f_min,
                                            static_cast<double>(j) / static_cast<double>(n - 1)));
  return out;
}

}  // namespace

std::string excitation_grammar() {
  std::string s;
  for (const KindDoc& k : kinds()) s += (s.empty() ? "" : "\n") + std::string(k.usage);
  return s;
}

ExcitationPoint parse_excitation_point(const std::string& text) {
  for (const ExcitationPoint p :
       {ExcitationPoint::kPlantInput, ExcitationPoint::kReference, ExcitationPoint::kOpenLoop})
    if (text == to_string(p)) return p;
  throw std::invalid_argument(
      fmt::format("--point \"{}\" is not one of plant-input, reference, open-loop", text));
}

ExcitationPlan parse_excitation(const std::string& spec, double rate_hz) {
  if (!(rate_hz > 0.0) || !std::isfinite(rate_hz))
    throw std::invalid_argument(
        fmt::format("excitation \"{}\": the loop rate {} Hz is not valid", spec, rate_hz));
  const std::string_view whole = trim(spec);
  const auto colon = whole.find(':');
  const std::string_view name = trim(whole.substr(0, colon));
  const KindDoc* kind = nullptr;
  for (const KindDoc& k : kinds())
    if (k.name == name) kind = &k;
  if (kind == nullptr)
    throw std::invalid_argument(fmt::format("excitation \"{}\": {} kind \"{}\"; kinds are {}", spec,
                                            name.empty() ? "no" : "unknown", name, kind_list()));
  Fields f(spec, *kind);
  const std::string_view params =
      colon == std::string_view::npos ? std::string_view{} : trim(whole.substr(colon + 1));
  if (!params.empty()) {
    for (const std::string_view raw : split(params, ',')) {
      const std::string_view item = trim(raw);
      if (item.empty()) f.fail(fmt::format("empty parameter in the list; write {}", kind->usage));
      const auto eq = item.find('=');
      if (eq == std::string_view::npos)
        f.fail(fmt::format("parameter \"{}\" has no value; write KEY=VALUE", item));
      f.add(trim(item.substr(0, eq)), trim(item.substr(eq + 1)));
    }
  }

  ExcitationPlan p;
  p.source = kind->source;
  p.spec = spec;
  p.rate_hz = rate_hz;
  const double nyquist = rate_hz / 2.0;
  switch (kind->source) {
    case ExcitationSource::kTable: {
      id::MultisineSpec ms;
      ms.sample_rate_hz = rate_hz;
      ms.f_min_hz = f.positive("f-min");
      ms.f_max_hz = f.positive("f-max");
      f.check(ms.f_max_hz > ms.f_min_hz, "f-max",
              fmt::format("must be above f-min = {} Hz", ms.f_min_hz));
      f.check(ms.f_max_hz < nyquist, "f-max",
              fmt::format("must be below half the loop rate, {} Hz", nyquist));
      ms.lines = static_cast<int>(f.integer("lines", 1, 1000000));
      if (f.has("amplitude") == f.has("rms"))
        f.fail("give exactly one of amplitude (the peak of d) and rms");
      ms.amplitude_kind = f.has("rms") ? id::AmplitudeKind::kRms : id::AmplitudeKind::kPeak;
      ms.amplitude = f.positive(f.has("rms") ? "rms" : "amplitude");
      const double period_s = f.positive("period-s");
      const double n = std::round(period_s * rate_hz);
      f.check(n >= 8 && n <= 1e8, "period-s",
              fmt::format("one period must hold 8 .. 1e8 samples at {} Hz", rate_hz));
      ms.period_samples = static_cast<int>(n);
      f.check(ms.f_min_hz * period_s >= 0.5, "f-min",
              fmt::format("the lowest line is 1/period-s = {} Hz", 1.0 / period_s));
      p.transient_periods = static_cast<int>(f.integer("transient", 1, 0, 1000000));
      p.periods = static_cast<int>(f.integer("periods", 1, 1000000000));
      f.check(p.periods > p.transient_periods, "periods",
              fmt::format("must be more than transient = {} (the periods discarded)",
                          p.transient_periods));
      if (f.has("phase")) {
        const std::string& ph = f.text("phase");
        if (ph == "schroeder")
          ms.phase = id::MultisinePhase::kSchroeder;
        else if (ph == "random")
          ms.phase = id::MultisinePhase::kRandom;
        else if (ph == "zero")
          ms.phase = id::MultisinePhase::kZero;
        else
          f.check(false, "phase", "expected schroeder, random or zero");
      }
      ms.seed =
          static_cast<std::uint64_t>(f.integer("seed", 1, 0, std::numeric_limits<long>::max()));
      if (f.has("dense")) {
        for (const std::string_view band : split(f.text("dense"), ';')) {
          const auto dash = band.find('-', 1);  // not a leading sign
          if (dash == std::string_view::npos)
            f.check(false, "dense", fmt::format("band \"{}\" is not HZ-HZ", band));
          const double lo = f.number_of("dense", band.substr(0, dash));
          const double hi = f.number_of("dense", band.substr(dash + 1));
          f.check(lo > 0 && hi > lo && hi < nyquist, "dense",
                  fmt::format("band \"{}\": need 0 < low < high < {} Hz", band, nyquist));
          const auto k0 = static_cast<int>(std::ceil(lo * period_s - 1e-9));
          const auto k1 = static_cast<int>(std::floor(hi * period_s + 1e-9));
          for (int k = std::max(k0, 1); k <= k1 && k < ms.period_samples / 2; ++k)
            ms.extra_bins.push_back(k);
        }
      }
      p.multisine = designed(f, [&] { return id::design_multisine(ms); });
      p.period_samples = p.multisine.period_samples;
      p.bins = p.multisine.bins;
      p.amplitude_peak = p.multisine.peak;
      break;
    }
    case ExcitationSource::kSteppedSine: {
      id::SteppedSineSpec ss;
      ss.sample_rate_hz = rate_hz;
      if (f.has("f") == f.has("f-min")) f.fail("give either f=HZ;HZ;... or f-min, f-max and lines");
      if (f.has("f")) {
        for (const std::string_view v : split(f.text("f"), ';'))
          ss.frequencies_hz.push_back(f.number_of("f", v));
      } else {
        const double lo = f.positive("f-min"), hi = f.positive("f-max");
        f.check(hi >= lo, "f-max", fmt::format("must be at least f-min = {} Hz", lo));
        ss.frequencies_hz = log_spaced(lo, hi, f.integer("lines", 1, id::kMaxSteppedSineSteps));
      }
      f.check(static_cast<int>(ss.frequencies_hz.size()) <= id::kMaxSteppedSineSteps, "f",
              fmt::format("at most {} frequencies", id::kMaxSteppedSineSteps));
      ss.amplitude = f.positive("amplitude");
      ss.settle_cycles = static_cast<int>(f.integer("settle-cycles", 10, 0, 1000000));
      ss.measure_cycles = static_cast<int>(f.integer("measure-cycles", 10, 1, 1000000));
      ss.blocks = static_cast<int>(f.integer("blocks", 4, 1, 100000));
      p.stepped = designed(f, [&] { return id::design_stepped_sine(ss); });
      p.amplitude_peak = ss.amplitude;
      break;
    }
    case ExcitationSource::kLogChirp: {
      id::LogChirpSpec cs;
      cs.sample_rate_hz = rate_hz;
      cs.f0_hz = f.positive("f0");
      cs.f1_hz = f.positive("f1");
      cs.duration_s = f.positive("duration");
      cs.amplitude = f.positive("amplitude");
      p.chirp = designed(f, [&] { return id::design_log_chirp(cs); });
      const double seg_s = f.has("segment-s") ? f.positive("segment-s") : cs.duration_s / 4.0;
      f.check(seg_s <= cs.duration_s, "segment-s",
              fmt::format("must be at most duration = {} s", cs.duration_s));
      p.segment_samples = static_cast<int>(std::lround(seg_s * rate_hz));
      f.check(p.segment_samples >= 8, "segment-s",
              fmt::format("a segment must hold at least 8 samples at {} Hz", rate_hz));
      p.amplitude_peak = cs.amplitude;
      break;
    }
    case ExcitationSource::kPrbs: {
      id::PrbsSpec ps;
      ps.order = static_cast<int>(f.integer("order", id::kMinPrbsOrder, id::kMaxPrbsOrder));
      ps.amplitude = f.positive("amplitude");
      ps.divider = static_cast<int>(f.integer("divider", 1, 1, 1000000));
      p.prbs = designed(f, [&] { return id::design_prbs(ps); });
      p.transient_periods = static_cast<int>(f.integer("transient", 1, 0, 1000000));
      p.periods = static_cast<int>(f.integer("periods", 1, 1000000000));
      f.check(p.periods > p.transient_periods, "periods",
              fmt::format("must be more than transient = {} (the periods discarded)",
                          p.transient_periods));
      p.period_samples = p.prbs.period_samples();
      const double df = rate_hz / static_cast<double>(p.period_samples);
      const double f_lo = f.number("f-min", df);
      const double f_hi = f.number("f-max", 0.4 * rate_hz / ps.divider);
      f.check(f_lo > 0, "f-min", "must be > 0");
      f.check(f_hi > f_lo && f_hi < nyquist, "f-max",
              fmt::format("must be above f-min and below {} Hz", nyquist));
      for (long k = 1; k < p.period_samples / 2; ++k) {
        const double fk = static_cast<double>(k) * df;
        if (fk >= f_lo - 1e-9 * df && fk <= f_hi + 1e-9 * df) p.bins.push_back(static_cast<int>(k));
      }
      f.check(!p.bins.empty(), "f-max",
              fmt::format("no bin of the period (spacing {} Hz) lies in f-min..f-max", df));
      p.amplitude_peak = ps.amplitude;
      break;
    }
    case ExcitationSource::kNone:
      break;
  }
  return p;
}

std::uint64_t ExcitationPlan::cycles() const noexcept {
  switch (source) {
    case ExcitationSource::kTable:
    case ExcitationSource::kPrbs:
      return static_cast<std::uint64_t>(periods) * static_cast<std::uint64_t>(period_samples);
    case ExcitationSource::kSteppedSine:
      return static_cast<std::uint64_t>(stepped.total_samples);
    case ExcitationSource::kLogChirp:
      return static_cast<std::uint64_t>(chirp.samples);
    case ExcitationSource::kNone:
      break;
  }
  return 0;
}

Excitation ExcitationPlan::excitation(ExcitationPoint point,
                                      std::uint32_t fade_cycles) const noexcept {
  switch (source) {
    case ExcitationSource::kTable:
      return Excitation::from_table(multisine.table.data(), multisine.table.size(), cycles(), point,
                                    fade_cycles);
    case ExcitationSource::kSteppedSine:
      return Excitation::from_stepped_sine(stepped.generator, point, fade_cycles);
    case ExcitationSource::kLogChirp:
      return Excitation::from_chirp(chirp, point, fade_cycles);
    case ExcitationSource::kPrbs:
      return Excitation::from_prbs(prbs, cycles(), point, fade_cycles);
    case ExcitationSource::kNone:
      break;
  }
  return Excitation{};
}

std::string ExcitationPlan::describe() const {
  switch (source) {
    case ExcitationSource::kTable:
      return fmt::format(
          "multisine, {} lines {:.6g}..{:.6g} Hz, peak {:.4g} (rms {:.4g}, crest factor {:.2f}), "
          "{} periods of "
          "{:.6g} s ({} discarded)",
          multisine.bins.size(), multisine.freqs_hz.front(), multisine.freqs_hz.back(),
          multisine.peak, multisine.rms, multisine.crest_factor, periods, multisine.period_s(),
          transient_periods);
    case ExcitationSource::kSteppedSine:
      return fmt::format("stepped sine, {} frequencies {:.6g}..{:.6g} Hz, peak {:.4g}, {:.6g} s",
                         stepped.steps.size(), stepped.steps.front().f_hz,
                         stepped.steps.back().f_hz, stepped.amplitude, duration_s());
    case ExcitationSource::kLogChirp:
      return fmt::format(
          "log chirp, {:.6g} -> {:.6g} Hz in {:.6g} s, peak {:.4g}, Welch segments of {:.6g} s",
          chirp.frequency_hz(0, rate_hz), chirp.frequency_hz(chirp.samples, rate_hz), duration_s(),
          chirp.amplitude, segment_samples / rate_hz);
    case ExcitationSource::kPrbs:
      return fmt::format(
          "PRBS order {}, divider {}, +-{:.4g}, {} periods of {:.6g} s ({} discarded), {} bins",
          prbs.order, prbs.divider, prbs.amplitude, periods,
          static_cast<double>(period_samples) / rate_hz, transient_periods, bins.size());
    case ExcitationSource::kNone:
      break;
  }
  return "none";
}

std::string ExcitationPlan::progress(std::uint64_t samples_done) const {
  switch (source) {
    case ExcitationSource::kTable:
    case ExcitationSource::kPrbs: {
      const std::uint64_t k =
          std::min<std::uint64_t>(samples_done / static_cast<std::uint64_t>(period_samples) + 1,
                                  static_cast<std::uint64_t>(periods));
      return fmt::format("period {} of {}", k, periods);
    }
    case ExcitationSource::kSteppedSine: {
      std::size_t j = 0;
      while (j + 1 < stepped.steps.size() &&
             static_cast<long>(samples_done) >= stepped.steps[j].end())
        ++j;
      return fmt::format("frequency {} of {} ({:.6g} Hz)", j + 1, stepped.steps.size(),
                         stepped.steps[j].f_hz);
    }
    case ExcitationSource::kLogChirp:
      return fmt::format("{:.2f} of {:.2f} s", static_cast<double>(samples_done) / rate_hz,
                         duration_s());
    case ExcitationSource::kNone:
      break;
  }
  return "";
}

}  // namespace nanoloop::daemon
