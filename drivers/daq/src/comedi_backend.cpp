#include "nanoloop/drivers/daq/comedi_backend.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace nanoloop::drivers::daq {

using hal::BackendError;
using hal::ChannelInfo;
using hal::CycleStatus;
using hal::Sample;
using hal::SampleStatus;

std::string_view to_string(Conversion c) noexcept {
  switch (c) {
    case Conversion::kDigital:
      return "digital";
    case Conversion::kSoftcal:
      return "softcal";
    case Conversion::kHardcal:
      return "hardcal";
    case Conversion::kRange:
      return "range";
  }
  return "?";
}

// Offsets, not pointers, into the data vectors: nothing dangles if a vector is rebuilt.
struct ComediBackend::AnalogIn {
  std::size_t input = 0;  ///< index into inputs_ and the samples span
  std::size_t insn = 0;   ///< its INSN_READ in the read list
  std::size_t data = 0;   ///< its sample in read_data_
  lsampl_t maxdata = 0;
  Conversion conversion = Conversion::kRange;
  comedi_polynomial_t poly{};  ///< softcal / hardcal, COMEDI_TO_PHYSICAL
  comedi_range range{};
};

struct ComediBackend::AnalogOut {
  std::size_t output = 0;
  std::size_t insn = 0;
  std::size_t data = 0;
  lsampl_t maxdata = 0;
  Conversion conversion = Conversion::kRange;
  comedi_polynomial_t poly{};  ///< softcal / hardcal, COMEDI_FROM_PHYSICAL
  comedi_range range{};
  lsampl_t code = 0;  ///< what the line holds: the last accepted value's code

  /// The code for `phys` (already inside the comedi range); sets `clamped` when the converter
  /// cannot reach it.
  lsampl_t code_for(double phys, bool& clamped) noexcept;
};

struct ComediBackend::DigitalLine {
  std::size_t index = 0;  ///< into inputs_ (digital_in) or outputs_ (digital_out)
  std::size_t block = 0;  ///< its BitsBlock
  unsigned bit = 0;       ///< channel - block base
};

/// One INSN_BITS: up to 32 lines of one subdevice from `base` on (comedi_dio_bitfield2's
/// layout: data[0] = write mask, data[1] = bits in, state out).
struct ComediBackend::BitsBlock {
  unsigned subdevice = 0;
  unsigned base = 0;
  std::size_t insn = 0;
  std::size_t data = 0;
  lsampl_t mask = 0;  ///< lines written (0 for an input block)
  lsampl_t bits = 0;  ///< the output lines' values
};

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string number(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

std::string subdevice_type_name(int type) {
  static constexpr const char* names[] = {
      "unused",  "analog input", "analog output", "digital input", "digital output", "digital I/O",
      "counter", "timer",        "memory",        "calibration",   "processor",      "serial",
      "PWM"};
  if (type >= 0 && type < static_cast<int>(std::size(names))) return names[type];
  return "type " + std::to_string(type);
}

std::string unit_name(unsigned unit) {
  switch (unit) {
    case UNIT_volt:
      return "V";
    case UNIT_mA:
      return "mA";
    default:
      return "(no unit)";
  }
}

std::string range_text(const comedi_range& r) {
  return "[" + number(r.min) + ", " + number(r.max) + "] " + unit_name(r.unit);
}

bool type_fits(ChannelKind k, int type) {
  switch (k) {
    case ChannelKind::kAnalogIn:
      return type == COMEDI_SUBD_AI;
    case ChannelKind::kAnalogOut:
      return type == COMEDI_SUBD_AO;
    case ChannelKind::kDigitalIn:
      return type == COMEDI_SUBD_DI || type == COMEDI_SUBD_DIO;
    case ChannelKind::kDigitalOut:
      return type == COMEDI_SUBD_DO || type == COMEDI_SUBD_DIO;
  }
  return false;
}

std::string expected_types(ChannelKind k) {
  switch (k) {
    case ChannelKind::kAnalogIn:
      return "analog input";
    case ChannelKind::kAnalogOut:
      return "analog output";
    case ChannelKind::kDigitalIn:
      return "digital input or digital I/O";
    case ChannelKind::kDigitalOut:
      return "digital output or digital I/O";
  }
  return "?";
}

unsigned aref_code(Aref a) {
  switch (a) {
    case Aref::kGround:
      return AREF_GROUND;
    case Aref::kCommon:
      return AREF_COMMON;
    case Aref::kDiff:
      return AREF_DIFF;
    case Aref::kOther:
      return AREF_OTHER;
  }
  return AREF_GROUND;
}

int aref_flag(Aref a) {
  switch (a) {
    case Aref::kGround:
      return SDF_GROUND;
    case Aref::kCommon:
      return SDF_COMMON;
    case Aref::kDiff:
      return SDF_DIFF;
    case Aref::kOther:
      return SDF_OTHER;
  }
  return 0;
}

std::string supported_arefs(int flags) {
  std::string s;
  for (Aref a : {Aref::kGround, Aref::kCommon, Aref::kDiff, Aref::kOther}) {
    if ((flags & aref_flag(a)) != 0) s += (s.empty() ? "" : ", ") + std::string(to_string(a));
  }
  return s;
}

/// comedilib's apply_polynomial (lib/calib.c), for the bounds check comedi_from_physical leaves
/// to its caller.
double polynomial(const comedi_polynomial_t& p, double x) noexcept {
  double value = 0.0;
  double term = 1.0;
  for (unsigned i = 0; i <= p.order && i < COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS; ++i) {
    value += p.coefficients[i] * term;
    term *= x - p.expansion_origin;
  }
  return value;
}

/// A polynomial comedilib can apply (it asserts order < 4) with finite values at both ends of
/// the interval it will see.
bool usable(const comedi_polynomial_t& p, double lo, double hi) {
  if (p.order >= COMEDI_MAX_NUM_POLYNOMIAL_COEFFICIENTS) return false;
  if (!std::isfinite(p.expansion_origin)) return false;
  for (unsigned i = 0; i <= p.order; ++i) {
    if (!std::isfinite(p.coefficients[i])) return false;
  }
  return std::isfinite(polynomial(p, lo)) && std::isfinite(polynomial(p, hi));
}

void saturating_increment(std::uint16_t& n) noexcept {
  if (n != std::numeric_limits<std::uint16_t>::max()) ++n;
}

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error("comedi: " + what); }

}  // namespace

lsampl_t ComediBackend::AnalogOut::code_for(double phys, bool& clamped) noexcept {
  if (conversion == Conversion::kRange)
    return comedi_from_phys(phys, &range, maxdata);  // clamps to [0, maxdata] itself
  // comedi_from_physical is nearbyint(polynomial) cast to lsampl_t with no bounds check (a
  // negative value would wrap); a calibrated DAC may not reach the ends of the nominal range.
  const double c = polynomial(poly, phys);
  if (!(c > -0.5)) {
    clamped = true;
    return 0;
  }
  if (c >= static_cast<double>(maxdata) + 0.5) {
    clamped = true;
    return maxdata;
  }
  return comedi_from_physical(phys, &poly);
}

ComediBackend::ComediBackend(ComediConfig config, double sample_period_s, ComediCalls calls)
    : config_(std::move(config)), dt_s_(sample_period_s), calls_(calls) {
  if (!(sample_period_s > 0.0) || !std::isfinite(sample_period_s))
    throw std::invalid_argument("comedi: the sample period must be finite and > 0");
  const bool complete =
      calls_.open && calls_.close && calls_.last_error && calls_.strerror &&
      calls_.get_driver_name && calls_.get_board_name && calls_.get_n_subdevices &&
      calls_.get_subdevice_type && calls_.get_subdevice_flags && calls_.get_n_channels &&
      calls_.get_n_ranges && calls_.get_range && calls_.get_maxdata && calls_.dio_config &&
      calls_.get_default_calibration_path && calls_.parse_calibration_file &&
      calls_.cleanup_calibration && calls_.get_softcal_converter && calls_.get_hardcal_converter &&
      calls_.do_insnlist;
  if (!complete) throw std::invalid_argument("comedi: the comedilib call table has an empty entry");
  for (const ComediChannelSpec& c : config_.channels) {
    ChannelInfo info;
    info.name = c.name;
    info.direction = is_input(c.kind) ? hal::Direction::kInput : hal::Direction::kOutput;
    info.unit = c.unit;
    info.scaling = {c.scale, c.offset};
    info.range = {c.min, c.max};
    (is_input(c.kind) ? inputs_ : outputs_).push_back(std::move(info));
  }
}

ComediBackend::~ComediBackend() { close(); }

ComediCounters ComediBackend::counters() const noexcept {
  return {reads_.load(std::memory_order_relaxed),
          read_errors_.load(std::memory_order_relaxed),
          writes_.load(std::memory_order_relaxed),
          write_errors_.load(std::memory_order_relaxed),
          last_read_result_.load(std::memory_order_relaxed),
          last_write_result_.load(std::memory_order_relaxed)};
}

void ComediBackend::open() {
  if (dev_ != nullptr) fail(config_.device + " is already open");
  comedi_t* dev = calls_.open(config_.device.c_str());
  if (dev == nullptr) {
    const int e = calls_.last_error();
    const char* text = calls_.strerror(e);
    std::string hint;
    if (e == ENOENT || e == ENODEV || e == ENXIO)
      hint =
          " (is the comedi driver loaded and the board attached? modprobe the driver, e.g. "
          "ni_pcimio, or comedi_config for a legacy board)";
    else if (e == EACCES || e == EPERM)
      hint =
          " (no permission: run as a user in the device's group, usually iocard, or add a "
          "udev rule)";
    fail(config_.device + ": cannot open: " + (text != nullptr ? text : "unknown error") + hint);
  }
  try {
    build(dev);
  } catch (...) {
    release();
    calls_.close(dev);
    throw;
  }
  dev_ = dev;
}

void ComediBackend::release() noexcept {
  ai_.clear();
  ao_.clear();
  di_.clear();
  do_.clear();
  di_blocks_.clear();
  do_blocks_.clear();
  read_insns_.clear();
  write_insns_.clear();
  read_data_.clear();
  write_data_.clear();
  read_list_ = {};
  write_list_ = {};
}

void ComediBackend::close() noexcept {
  if (dev_ == nullptr) return;
  calls_.close(dev_);
  dev_ = nullptr;
}

// The calibration file, loaded on the first analog channel that may use it and released when
// open() is done: only the polynomials are kept.
struct ComediBackend::CalibrationFile {
  explicit CalibrationFile(const ComediCalls& c) : calls(c) {}
  CalibrationFile(const CalibrationFile&) = delete;
  CalibrationFile& operator=(const CalibrationFile&) = delete;
  ~CalibrationFile() {
    if (parsed != nullptr) calls.cleanup_calibration(parsed);
  }
  const ComediCalls& calls;
  comedi_calibration_t* parsed = nullptr;
  bool tried = false;
  std::string path;
};

void ComediBackend::build(comedi_t* dev) {
  release();
  reports_.clear();
  notes_.clear();
  const int n_subdevices = describe_device(dev);
  CalibrationFile cal(calls_);
  std::size_t n_in = 0;
  std::size_t n_out = 0;
  for (const ComediChannelSpec& c : config_.channels) {
    const std::string where = describe(c);
    const LineFacts facts = check_line(dev, n_subdevices, c.kind, c.subdevice, c.channel, where);
    if (is_analog(c.kind))
      add_analog(dev, c, facts, cal, n_in, n_out);
    else
      add_digital(dev, c, facts, n_in, n_out);
  }
  if (config_.watchdog.enabled) {
    const WatchdogSpec& w = config_.watchdog;
    const std::string where = "watchdog line (watchdog.subdevice " + std::to_string(w.subdevice) +
                              " channel " + std::to_string(w.channel) + ")";
    const LineFacts facts =
        check_line(dev, n_subdevices, ChannelKind::kDigitalOut, w.subdevice, w.channel, where);
    configure_digital(dev, ChannelKind::kDigitalOut, w.subdevice, w.channel, facts, where);
    notes_.push_back(where + ": toggled every cycle, a " + number(0.5 / dt_s_) +
                     " Hz square wave while the loop runs");
  }
  build_instruction_lists();
  set_initial_codes();
}

int ComediBackend::describe_device(comedi_t* dev) {
  const char* driver = calls_.get_driver_name(dev);
  const char* board = calls_.get_board_name(dev);
  notes_.push_back(config_.device + ": driver " + (driver != nullptr ? driver : "?") + ", board " +
                   (board != nullptr ? board : "?"));
  const int n_subdevices = calls_.get_n_subdevices(dev);
  if (n_subdevices < 0)
    fail(config_.device +
         ": cannot read the subdevice count: " + calls_.strerror(calls_.last_error()));
  return n_subdevices;
}

ComediBackend::LineFacts ComediBackend::check_line(comedi_t* dev, int n_subdevices,
                                                   ChannelKind kind, unsigned subdevice,
                                                   unsigned channel, const std::string& where) {
  if (subdevice >= static_cast<unsigned>(n_subdevices))
    fail(where + ": the device has " + std::to_string(n_subdevices) + " subdevices (0.." +
         std::to_string(n_subdevices - 1) + ")");
  const int type = calls_.get_subdevice_type(dev, subdevice);
  if (!type_fits(kind, type))
    fail(where + ": subdevice " + std::to_string(subdevice) + " is " + subdevice_type_name(type) +
         ", expected " + expected_types(kind));
  const int n_channels = calls_.get_n_channels(dev, subdevice);
  if (n_channels < 0 || channel >= static_cast<unsigned>(n_channels))
    fail(where + ": channel " + std::to_string(channel) + " out of range: subdevice " +
         std::to_string(subdevice) + " has " + std::to_string(std::max(n_channels, 0)) +
         " channels" +
         (n_channels > 0 ? " (0.." + std::to_string(n_channels - 1) + ")" : std::string()));
  return {type, calls_.get_subdevice_flags(dev, subdevice),
          calls_.get_maxdata(dev, subdevice, channel)};
}

void ComediBackend::configure_digital(comedi_t* dev, ChannelKind kind, unsigned subdevice,
                                      unsigned channel, const LineFacts& facts,
                                      const std::string& where) {
  if (facts.maxdata != 1)
    fail(where + ": maxdata " + std::to_string(facts.maxdata) +
         ", a digital line has 1 (is this subdevice really digital?)");
  if (facts.type != COMEDI_SUBD_DIO) return;
  const unsigned dir = kind == ChannelKind::kDigitalIn ? COMEDI_INPUT : COMEDI_OUTPUT;
  if (calls_.dio_config(dev, subdevice, channel, dir) < 0)
    fail(where + ": cannot configure the line as " + (dir == COMEDI_INPUT ? "input" : "output") +
         ": " + calls_.strerror(calls_.last_error()));
}

void ComediBackend::add_digital(comedi_t* dev, const ComediChannelSpec& c, const LineFacts& facts,
                                std::size_t& n_in, std::size_t& n_out) {
  configure_digital(dev, c.kind, c.subdevice, c.channel, facts, describe(c));
  reports_.push_back({c.name, Conversion::kDigital, {}, facts.maxdata});
  if (c.kind == ChannelKind::kDigitalIn)
    di_.push_back({n_in++, 0, c.channel % 32});
  else
    do_.push_back({n_out++, 0, c.channel % 32});
}

comedi_range ComediBackend::check_analog(comedi_t* dev, const ComediChannelSpec& c,
                                         const LineFacts& facts) {
  const std::string where = describe(c);
  const int n_ranges = calls_.get_n_ranges(dev, c.subdevice, c.channel);
  if (n_ranges < 0 || c.range >= static_cast<unsigned>(n_ranges)) {
    std::string list;
    for (int i = 0; i < n_ranges; ++i) {
      const comedi_range* r =
          calls_.get_range(dev, c.subdevice, c.channel, static_cast<unsigned>(i));
      list += (list.empty() ? "" : ", ") + std::to_string(i) + ": " +
              (r != nullptr ? range_text(*r) : "?");
    }
    fail(where + ": range index " + std::to_string(c.range) + " out of range: the channel has " +
         std::to_string(std::max(n_ranges, 0)) + " ranges" +
         (list.empty() ? std::string() : " (" + list + ")"));
  }
  const comedi_range* rp = calls_.get_range(dev, c.subdevice, c.channel, c.range);
  if (rp == nullptr || !(rp->min < rp->max) || !std::isfinite(rp->min) || !std::isfinite(rp->max))
    fail(where + ": the device reports no usable range " + std::to_string(c.range));
  if (facts.maxdata < 2)
    fail(where + ": maxdata " + std::to_string(facts.maxdata) +
         ", an analog channel has at least 2 (is this subdevice really analog?)");
  constexpr int kArefFlags = SDF_GROUND | SDF_COMMON | SDF_DIFF | SDF_OTHER;
  if (facts.flags != -1 && (facts.flags & kArefFlags) != 0 &&
      (facts.flags & aref_flag(c.aref)) == 0)
    fail(where + ": aref " + std::string(to_string(c.aref)) + " is not supported by subdevice " +
         std::to_string(c.subdevice) + " (it supports: " + supported_arefs(facts.flags) + ")");
  return *rp;  // comedilib's pointer lives until close; keep a copy
}

void ComediBackend::load_calibration(comedi_t* dev, CalibrationFile& cal) {
  if (cal.tried) return;
  cal.tried = true;
  cal.path = config_.calibration_file;
  if (cal.path.empty()) {
    char* p = calls_.get_default_calibration_path(dev);
    if (p != nullptr) {
      cal.path = p;
      std::free(p);  // comedilib malloc()s it
    }
  }
  if (cal.path.empty()) {
    notes_.push_back("calibration: comedilib gives no default calibration file path");
    return;
  }
  cal.parsed = calls_.parse_calibration_file(cal.path.c_str());
  if (cal.parsed == nullptr) {
    if (!config_.calibration_file.empty())
      fail("calibration-file " + cal.path +
           ": cannot be read or parsed (comedi_parse_calibration_file failed)");
    notes_.push_back("calibration: no calibration file at " + cal.path);
  } else {
    notes_.push_back("calibration: using " + cal.path);
  }
}

Conversion ComediBackend::choose_conversion(comedi_t* dev, const ComediChannelSpec& c,
                                            const comedi_range& range, const LineFacts& facts,
                                            CalibrationFile& cal, comedi_polynomial_t& poly) {
  // Calibration order: softcal, hardcal, the range map.
  const std::string where = describe(c);
  const bool input = c.kind == ChannelKind::kAnalogIn;
  const comedi_conversion_direction direction = input ? COMEDI_TO_PHYSICAL : COMEDI_FROM_PHYSICAL;
  // The interval the polynomial sees: codes for an input, volts for an output.
  const double lo = input ? 0.0 : range.min;
  const double hi = input ? static_cast<double>(facts.maxdata) : range.max;
  const bool soft_calibrated = facts.flags != -1 && (facts.flags & SDF_SOFT_CALIBRATED) != 0;
  const bool use_file = config_.calibration == CalibrationMode::kAutomatic ||
                        config_.calibration == CalibrationMode::kSoft;
  poly = {};
  Conversion conversion = Conversion::kRange;
  if (use_file) {
    load_calibration(dev, cal);
    if (cal.parsed != nullptr && calls_.get_softcal_converter(c.subdevice, c.channel, c.range,
                                                              direction, cal.parsed, &poly) == 0) {
      if (!usable(poly, lo, hi))
        fail(where + ": the softcal polynomial in " + cal.path + " is not usable (order " +
             std::to_string(poly.order) + ", or non-finite coefficients)");
      conversion = Conversion::kSoftcal;
    }
  }
  if (conversion != Conversion::kSoftcal && soft_calibrated && use_file) {
    const std::string missing =
        cal.parsed == nullptr ? "there is no calibration file (" +
                                    (cal.path.empty() ? std::string("no path") : cal.path) + ")"
                              : cal.path + " has no " + (input ? "to-physical" : "from-physical") +
                                    " polynomial for channel " + std::to_string(c.channel) +
                                    " range " + std::to_string(c.range);
    if (config_.calibration == CalibrationMode::kSoft)
      fail(where + ": subdevice " + std::to_string(c.subdevice) + " calibrates in software and " +
           missing +
           " (run comedi_soft_calibrate, or set calibration: auto for the nominal conversion)");
    notes_.push_back(where + ": subdevice calibrates in software but " + missing +
                     ": nominal (uncalibrated) conversion");
  }
  if (conversion != Conversion::kSoftcal && config_.calibration != CalibrationMode::kNone &&
      calls_.get_hardcal_converter(dev, c.subdevice, c.channel, c.range, direction, &poly) == 0 &&
      usable(poly, lo, hi))
    conversion = Conversion::kHardcal;
  if (conversion == Conversion::kRange) poly = {};
  return conversion;
}

void ComediBackend::add_analog(comedi_t* dev, const ComediChannelSpec& c, const LineFacts& facts,
                               CalibrationFile& cal, std::size_t& n_in, std::size_t& n_out) {
  const comedi_range range = check_analog(dev, c, facts);
  comedi_polynomial_t poly{};
  const Conversion conversion = choose_conversion(dev, c, range, facts, cal, poly);
  notes_.push_back(describe(c) + ": " + std::string(to_string(conversion)) + ", range " +
                   std::to_string(c.range) + " " + range_text(range) + ", maxdata " +
                   std::to_string(facts.maxdata) + ", aref " + std::string(to_string(c.aref)));
  reports_.push_back({c.name, conversion, range, facts.maxdata});
  if (c.kind == ChannelKind::kAnalogIn) {
    AnalogIn a;
    a.input = n_in++;
    a.maxdata = facts.maxdata;
    a.conversion = conversion;
    a.poly = poly;
    a.range = range;
    ai_.push_back(a);
  } else {
    AnalogOut a;
    a.output = n_out++;
    a.maxdata = facts.maxdata;
    a.conversion = conversion;
    a.poly = poly;
    a.range = range;
    ao_.push_back(a);
  }
}

void ComediBackend::build_instruction_lists() {
  // The instruction lists, in config order; a digital block goes where its first line is.
  auto block_for = [](std::vector<BitsBlock>& blocks, std::vector<comedi_insn>& insns,
                      std::size_t& data, unsigned subdevice, unsigned channel) -> std::size_t {
    const unsigned base = channel - channel % 32;
    for (std::size_t b = 0; b < blocks.size(); ++b) {
      if (blocks[b].subdevice == subdevice && blocks[b].base == base) return b;
    }
    comedi_insn insn{};
    insn.insn = INSN_BITS;
    insn.n = 2;
    insn.subdev = subdevice;
    insn.chanspec = CR_PACK(base, 0, 0);
    blocks.push_back({subdevice, base, insns.size(), data, 0, 0});
    insns.push_back(insn);
    data += 2;
    return blocks.size() - 1;
  };
  std::size_t read_data = 0;
  std::size_t write_data = 0;
  std::size_t i_ai = 0;
  std::size_t i_ao = 0;
  std::size_t i_di = 0;
  std::size_t i_do = 0;
  for (const ComediChannelSpec& c : config_.channels) {
    switch (c.kind) {
      case ChannelKind::kAnalogIn: {
        AnalogIn& a = ai_[i_ai++];
        comedi_insn insn{};
        insn.insn = INSN_READ;
        insn.n = 1;
        insn.subdev = c.subdevice;
        insn.chanspec = CR_PACK(c.channel, c.range, aref_code(c.aref));
        a.insn = read_insns_.size();
        a.data = read_data++;
        read_insns_.push_back(insn);
        break;
      }
      case ChannelKind::kAnalogOut: {
        AnalogOut& a = ao_[i_ao++];
        comedi_insn insn{};
        insn.insn = INSN_WRITE;
        insn.n = 1;
        insn.subdev = c.subdevice;
        insn.chanspec = CR_PACK(c.channel, c.range, aref_code(c.aref));
        a.insn = write_insns_.size();
        a.data = write_data++;
        write_insns_.push_back(insn);
        break;
      }
      case ChannelKind::kDigitalIn: {
        DigitalLine& d = di_[i_di++];
        d.block = block_for(di_blocks_, read_insns_, read_data, c.subdevice, c.channel);
        break;
      }
      case ChannelKind::kDigitalOut: {
        DigitalLine& d = do_[i_do++];
        d.block = block_for(do_blocks_, write_insns_, write_data, c.subdevice, c.channel);
        do_blocks_[d.block].mask |= lsampl_t{1} << d.bit;
        break;
      }
    }
  }
  // The watchdog line comes last: it shares a block with other lines of its 32, or has its own.
  if (config_.watchdog.enabled) {
    const WatchdogSpec& w = config_.watchdog;
    watchdog_block_ = block_for(do_blocks_, write_insns_, write_data, w.subdevice, w.channel);
    watchdog_bit_ = lsampl_t{1} << (w.channel % 32);
    do_blocks_[watchdog_block_].mask |= watchdog_bit_;
  }
  read_data_.assign(read_data, 0);
  write_data_.assign(write_data, 0);
  for (const AnalogIn& a : ai_) read_insns_[a.insn].data = &read_data_[a.data];
  for (const BitsBlock& b : di_blocks_) read_insns_[b.insn].data = &read_data_[b.data];
  for (const AnalogOut& a : ao_) write_insns_[a.insn].data = &write_data_[a.data];
  for (const BitsBlock& b : do_blocks_) write_insns_[b.insn].data = &write_data_[b.data];
  read_list_.n_insns = static_cast<unsigned>(read_insns_.size());
  read_list_.insns = read_insns_.empty() ? nullptr : read_insns_.data();
  write_list_.n_insns = static_cast<unsigned>(write_insns_.size());
  write_list_.insns = write_insns_.empty() ? nullptr : write_insns_.data();
}

void ComediBackend::set_initial_codes() noexcept {
  // Before the first write an output holds the code of the SI value nearest 0 in its range.
  for (AnalogOut& a : ao_) {
    const ChannelInfo& ch = outputs_[a.output];
    const double si = ch.range.clamp(0.0);
    const double phys = std::clamp(ch.scaling.to_raw(si), a.range.min, a.range.max);
    bool clamped = false;
    a.code = a.code_for(phys, clamped);
  }
  watchdog_level_ = false;
  reads_.store(0, std::memory_order_relaxed);
  read_errors_.store(0, std::memory_order_relaxed);
  writes_.store(0, std::memory_order_relaxed);
  write_errors_.store(0, std::memory_order_relaxed);
  last_read_result_.store(0, std::memory_order_relaxed);
  last_write_result_.store(0, std::memory_order_relaxed);
}

CycleStatus ComediBackend::read_inputs(std::span<Sample> samples) noexcept {
  CycleStatus st;
  if (dev_ == nullptr) {
    st.error = BackendError::kNotOpen;
    return st;
  }
  if (samples.size() != inputs_.size()) {
    st.error = BackendError::kSizeMismatch;
    return st;
  }
  if (read_insns_.empty()) return st;
  for (const BitsBlock& b : di_blocks_) {
    read_data_[b.data] = 0;  // read only: write nothing
    read_data_[b.data + 1] = 0;
  }
  const int r = calls_.do_insnlist(dev_, &read_list_);
  const std::size_t done = r < 0 ? 0 : std::min(static_cast<std::size_t>(r), read_insns_.size());
  reads_.fetch_add(1, std::memory_order_relaxed);
  last_read_result_.store(r, std::memory_order_relaxed);
  if (done < read_insns_.size()) {
    st.error = BackendError::kIoError;
    read_errors_.fetch_add(1, std::memory_order_relaxed);
  }
  for (AnalogIn& a : ai_) {
    if (a.insn >= done) {
      samples[a.input] = {kNaN, SampleStatus::kFault};
      continue;
    }
    const lsampl_t code = read_data_[a.data];
    // The converter's rails: the true value is somewhere beyond them.
    if (code == 0 || code >= a.maxdata) {
      samples[a.input] = {kNaN, SampleStatus::kOutOfRange};
      continue;
    }
    const double phys = a.conversion == Conversion::kRange
                            ? comedi_to_phys(code, &a.range, a.maxdata)
                            : comedi_to_physical(code, &a.poly);
    const ChannelInfo& ch = inputs_[a.input];
    const double si = ch.scaling.to_si(phys);
    samples[a.input] = {si, hal::classify(ch, si)};
  }
  for (const DigitalLine& d : di_) {
    const BitsBlock& b = di_blocks_[d.block];
    samples[d.index] =
        b.insn < done
            ? Sample{static_cast<double>((read_data_[b.data + 1] >> d.bit) & 1U), SampleStatus::kOk}
            : Sample{kNaN, SampleStatus::kFault};
  }
  return st;
}

CycleStatus ComediBackend::write_outputs(std::span<const double> values) noexcept {
  CycleStatus st;
  if (dev_ == nullptr) {
    st.error = BackendError::kNotOpen;
    return st;
  }
  if (values.size() != outputs_.size()) {
    st.error = BackendError::kSizeMismatch;
    return st;
  }
  if (write_insns_.empty()) return st;
  for (AnalogOut& a : ao_) {
    const ChannelInfo& ch = outputs_[a.output];
    double si = values[a.output];
    if (!std::isfinite(si)) {
      saturating_increment(st.outputs_rejected);
    } else {
      bool clamped = !ch.range.contains(si);
      si = ch.range.clamp(si);
      double phys = ch.scaling.to_raw(si);
      if (phys < a.range.min || phys > a.range.max) {
        clamped = true;
        phys = std::clamp(phys, a.range.min, a.range.max);
      }
      a.code = a.code_for(phys, clamped);
      if (clamped) saturating_increment(st.outputs_clamped);
    }
    write_data_[a.data] = a.code;
  }
  for (const DigitalLine& d : do_) {
    const double v = values[d.index];
    BitsBlock& b = do_blocks_[d.block];
    if (!std::isfinite(v)) {
      saturating_increment(st.outputs_rejected);
      continue;
    }
    if (v < 0.0 || v > 1.0) saturating_increment(st.outputs_clamped);
    const lsampl_t bit = lsampl_t{1} << d.bit;
    b.bits = v >= 0.5 ? (b.bits | bit) : (b.bits & ~bit);
  }
  if (config_.watchdog.enabled) {
    // The charge pump: the opposite level of the last write, every write.
    watchdog_level_ = !watchdog_level_;
    BitsBlock& b = do_blocks_[watchdog_block_];
    b.bits = watchdog_level_ ? (b.bits | watchdog_bit_) : (b.bits & ~watchdog_bit_);
  }
  for (const BitsBlock& b : do_blocks_) {
    write_data_[b.data] = b.mask;
    write_data_[b.data + 1] = b.bits;
  }
  const int r = calls_.do_insnlist(dev_, &write_list_);
  writes_.fetch_add(1, std::memory_order_relaxed);
  last_write_result_.store(r, std::memory_order_relaxed);
  if (r < 0 || static_cast<std::size_t>(r) < write_insns_.size()) {
    st.error = BackendError::kIoError;
    write_errors_.fetch_add(1, std::memory_order_relaxed);
  }
  return st;
}

std::unique_ptr<hal::Backend> make_comedi_backend(const hal::Options& options,
                                                  const hal::BackendContext& context,
                                                  const ComediCalls& calls) {
  return std::make_unique<ComediBackend>(comedi_config_from_options(options),
                                         context.sample_period_s, calls);
}

void add_comedi_backend(hal::BackendRegistry& registry) {
  add_comedi_backend(registry, ComediCalls{});
}

void add_comedi_backend(hal::BackendRegistry& registry, const ComediCalls& calls) {
  registry.add("comedi", [calls](const hal::Options& options, const hal::BackendContext& context) {
    return make_comedi_backend(options, context, calls);
  });
}

}  // namespace nanoloop::drivers::daq
