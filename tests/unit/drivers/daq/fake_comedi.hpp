#pragma once
// A scripted comedi device behind the backend's ComediCalls seam, for the tests and the fuzzer.
//
// The device describes itself the way comedilib would (subdevice types and flags, channel
// counts, range tables, maxdata), answers comedi_do_insnlist by executing the instructions on
// its own state (INSN_READ returns code[subdevice][channel], INSN_WRITE stores into it,
// INSN_BITS applies the mask and returns the lines like the kernel's insn_bits handlers), and
// can be told to fail: a missing device with an errno, a short or failed insnlist on given
// calls, a failing DIO configuration or hardcal converter, a calibration file.
//
// The calls a device does not answer stay real: comedi_get_softcal_converter reads the
// (hand-made) comedi_calibration_t the test provides, and the conversions are comedilib's own.
// The hardcal converter answers like comedilib's (lib/calib.c: the nominal linear map of the
// range and maxdata), since the real one needs a real device to read them from.
//
// One device at a time: ScopedFakeDevice makes it the one fake_calls() talks to. comedi_t is
// opaque to the backend, so the "handle" open() returns is the FakeDevice itself.

#include <comedilib.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "nanoloop/drivers/daq/comedi_calls.hpp"

namespace nanoloop::drivers::daq::daqtest {

inline constexpr std::size_t kFakeMaxSubdevices = 16;
inline constexpr std::size_t kFakeMaxChannels = 64;

struct FakeSubdevice {
  int type = COMEDI_SUBD_UNUSED;
  int flags = 0;
  unsigned n_channels = 0;
  lsampl_t maxdata = 0;
  std::vector<comedi_range> ranges;
};

struct FakeDevice {
  std::string driver = "ni_pcimio";
  std::string board = "pci-6221";
  std::vector<FakeSubdevice> subdevices;

  // --- open / close ---
  bool open_fails = false;
  int error = 0;  ///< what comedi_errno() reports
  std::string opened_path;
  int opens = 0;
  int closes = 0;

  // --- calibration ---
  std::string default_calibration_path;         ///< "" -> nullptr
  comedi_calibration_t* calibration = nullptr;  ///< what any parse returns (nullptr: fails)
  std::string parsed_path;
  int cleanups = 0;
  bool hardcal_fails = false;

  // --- digital configuration ---
  bool dio_config_fails = false;
  struct DioConfig {
    unsigned subdevice, channel, direction;
  };
  std::vector<DioConfig> dio_configs;

  // --- the device's state ---
  /// AI: what INSN_READ returns; AO: what INSN_WRITE last stored.
  std::array<std::array<lsampl_t, kFakeMaxChannels>, kFakeMaxSubdevices> code{};
  /// Digital lines, bit c = channel c.
  std::array<std::uint64_t, kFakeMaxSubdevices> lines{};

  // --- the script for comedi_do_insnlist ---
  unsigned insnlist_calls = 0;  ///< every call, reads and writes
  unsigned refused = 0;         ///< instructions the kernel would have refused (EINVAL)
  const comedi_insnlist* last_list = nullptr;
  struct Override {
    unsigned call;  ///< 0-based index among all insnlist calls
    int result;     ///< -1, or the number of instructions that complete
  };
  std::array<Override, 8> overrides{};
  std::size_t n_overrides = 0;
  unsigned fail_every = 0;  ///< if > 0: every fail_every-th call (1-based) returns fail_result
  int fail_result = -1;
  /// Called at the start of every insnlist call (e.g. to move the codes along).
  void (*before_insnlist)(FakeDevice&) = nullptr;

  void override_call(unsigned call, int result) { overrides.at(n_overrides++) = {call, result}; }

  [[nodiscard]] const FakeSubdevice* subdevice(unsigned s) const {
    return s < subdevices.size() ? &subdevices[s] : nullptr;
  }
};

inline FakeDevice*& current_fake() {
  static FakeDevice* fake = nullptr;
  return fake;
}

class ScopedFakeDevice {
 public:
  explicit ScopedFakeDevice(FakeDevice& d) : previous_(current_fake()) { current_fake() = &d; }
  ScopedFakeDevice(const ScopedFakeDevice&) = delete;
  ScopedFakeDevice& operator=(const ScopedFakeDevice&) = delete;
  ~ScopedFakeDevice() { current_fake() = previous_; }

 private:
  FakeDevice* previous_;
};

namespace detail {

inline FakeDevice& dev(comedi_t* d) { return *reinterpret_cast<FakeDevice*>(d); }

/// Executes one instruction like the kernel would; false for one it would refuse (EINVAL).
inline bool execute(FakeDevice& d, comedi_insn& insn) {
  const FakeSubdevice* s = d.subdevice(insn.subdev);
  if (s == nullptr || insn.data == nullptr || insn.subdev >= kFakeMaxSubdevices) return false;
  const unsigned chan = CR_CHAN(insn.chanspec);
  switch (insn.insn) {
    case INSN_READ:
      if (s->type != COMEDI_SUBD_AI || chan >= s->n_channels || chan >= kFakeMaxChannels ||
          CR_RANGE(insn.chanspec) >= s->ranges.size())
        return false;
      for (unsigned i = 0; i < insn.n; ++i) insn.data[i] = d.code[insn.subdev][chan];
      return true;
    case INSN_WRITE:
      if (s->type != COMEDI_SUBD_AO || chan >= s->n_channels || chan >= kFakeMaxChannels ||
          CR_RANGE(insn.chanspec) >= s->ranges.size() || insn.n == 0)
        return false;
      for (unsigned i = 0; i < insn.n; ++i) {
        if (insn.data[i] > s->maxdata) return false;  // the comedi core refuses such data
      }
      d.code[insn.subdev][chan] = insn.data[insn.n - 1];
      return true;
    case INSN_BITS: {
      if (s->type != COMEDI_SUBD_DI && s->type != COMEDI_SUBD_DO && s->type != COMEDI_SUBD_DIO)
        return false;
      if (insn.n != 2 || chan % 32 != 0 || chan >= s->n_channels) return false;
      const std::uint64_t mask = std::uint64_t{insn.data[0]} << chan;
      const std::uint64_t bits = std::uint64_t{insn.data[1]} << chan;
      if (s->type == COMEDI_SUBD_DI && mask != 0) return false;
      std::uint64_t& state = d.lines[insn.subdev];
      state = (state & ~mask) | (bits & mask);
      insn.data[1] = static_cast<lsampl_t>(state >> chan);
      return true;
    }
    default:
      return false;
  }
}

}  // namespace detail

/// The seam wired to current_fake().
inline ComediCalls fake_calls() {
  ComediCalls c;
  c.open = [](const char* path) -> comedi_t* {
    FakeDevice* d = current_fake();
    if (d == nullptr) {
      errno = ENOENT;
      return nullptr;
    }
    d->opened_path = path;
    if (d->open_fails) return nullptr;
    ++d->opens;
    return reinterpret_cast<comedi_t*>(d);
  };
  c.close = [](comedi_t* d) {
    ++detail::dev(d).closes;
    return 0;
  };
  c.last_error = [] { return current_fake() != nullptr ? current_fake()->error : ENOENT; };
  c.strerror = &::comedi_strerror;
  c.get_driver_name = [](comedi_t* d) { return detail::dev(d).driver.c_str(); };
  c.get_board_name = [](comedi_t* d) { return detail::dev(d).board.c_str(); };
  c.get_n_subdevices = [](comedi_t* d) {
    return static_cast<int>(detail::dev(d).subdevices.size());
  };
  c.get_subdevice_type = [](comedi_t* d, unsigned s) {
    const FakeSubdevice* sd = detail::dev(d).subdevice(s);
    return sd != nullptr ? sd->type : -1;
  };
  c.get_subdevice_flags = [](comedi_t* d, unsigned s) {
    const FakeSubdevice* sd = detail::dev(d).subdevice(s);
    return sd != nullptr ? sd->flags : -1;
  };
  c.get_n_channels = [](comedi_t* d, unsigned s) {
    const FakeSubdevice* sd = detail::dev(d).subdevice(s);
    return sd != nullptr ? static_cast<int>(sd->n_channels) : -1;
  };
  c.get_n_ranges = [](comedi_t* d, unsigned s, unsigned ch) {
    const FakeSubdevice* sd = detail::dev(d).subdevice(s);
    return sd != nullptr && ch < sd->n_channels ? static_cast<int>(sd->ranges.size()) : -1;
  };
  c.get_range = [](comedi_t* d, unsigned s, unsigned ch, unsigned r) -> comedi_range* {
    FakeDevice& fd = detail::dev(d);
    if (s >= fd.subdevices.size()) return nullptr;
    FakeSubdevice& sd = fd.subdevices[s];
    return ch < sd.n_channels && r < sd.ranges.size() ? &sd.ranges[r] : nullptr;
  };
  c.get_maxdata = [](comedi_t* d, unsigned s, unsigned ch) -> lsampl_t {
    const FakeSubdevice* sd = detail::dev(d).subdevice(s);
    return sd != nullptr && ch < sd->n_channels ? sd->maxdata : 0;
  };
  c.dio_config = [](comedi_t* d, unsigned s, unsigned ch, unsigned dir) {
    FakeDevice& fd = detail::dev(d);
    if (fd.dio_config_fails) {
      fd.error = EIO;
      return -1;
    }
    fd.dio_configs.push_back({s, ch, dir});
    return 0;
  };
  c.get_default_calibration_path = [](comedi_t* d) -> char* {
    const std::string& p = detail::dev(d).default_calibration_path;
    return p.empty() ? nullptr : ::strdup(p.c_str());
  };
  c.parse_calibration_file = [](const char* path) -> comedi_calibration_t* {
    FakeDevice* d = current_fake();
    if (d == nullptr) return nullptr;
    d->parsed_path = path;
    return d->calibration;
  };
  c.cleanup_calibration = [](comedi_calibration_t*) {
    if (current_fake() != nullptr) ++current_fake()->cleanups;
  };
  c.get_softcal_converter = &::comedi_get_softcal_converter;
  c.get_hardcal_converter = [](comedi_t* d, unsigned s, unsigned ch, unsigned r,
                               comedi_conversion_direction direction,
                               comedi_polynomial_t* p) -> int {
    FakeDevice& fd = detail::dev(d);
    const FakeSubdevice* sd = fd.subdevice(s);
    if (fd.hardcal_fails || sd == nullptr || ch >= sd->n_channels || r >= sd->ranges.size() ||
        sd->maxdata == 0)
      return -1;
    const comedi_range& rng = sd->ranges[r];
    const double maxdata = sd->maxdata;
    p->order = 1;
    if (direction == COMEDI_TO_PHYSICAL) {
      p->expansion_origin = 0.0;
      p->coefficients[0] = rng.min;
      p->coefficients[1] = (rng.max - rng.min) / maxdata;
    } else {
      p->expansion_origin = rng.min;
      p->coefficients[0] = 0.0;
      p->coefficients[1] = maxdata / (rng.max - rng.min);
    }
    return 0;
  };
  c.do_insnlist = [](comedi_t* d, comedi_insnlist* list) -> int {
    FakeDevice& fd = detail::dev(d);
    const unsigned call = fd.insnlist_calls++;
    fd.last_list = list;
    if (fd.before_insnlist != nullptr) fd.before_insnlist(fd);
    int result = static_cast<int>(list->n_insns);
    for (std::size_t i = 0; i < fd.n_overrides; ++i) {
      if (fd.overrides[i].call == call) result = fd.overrides[i].result;
    }
    if (fd.fail_every > 0 && (call + 1) % fd.fail_every == 0) result = fd.fail_result;
    const unsigned performed =
        result < 0 ? 0U : std::min(static_cast<unsigned>(result), list->n_insns);
    for (unsigned i = 0; i < performed; ++i) {
      if (!detail::execute(fd, list->insns[i])) {
        ++fd.refused;
        fd.error = EINVAL;
        return -1;
      }
    }
    if (result < 0) fd.error = EIO;
    return result < 0 ? -1 : static_cast<int>(performed);
  };
  return c;
}

// --- a PCI-6221 as comedi's ni_pcimio driver presents it (the subdevices the tests use) ---

inline comedi_range volts(double min, double max) { return {min, max, UNIT_volt}; }

/// 0 AI: 16 channels, 16 bit, +-10/5/1/0.2 V, ground/common/diff/other, soft-calibrated
/// 1 AO: 2 channels, 16 bit, +-10 V, ground, soft-calibrated
/// 2 DIO: 8 lines (port 0)
/// 3 unused, 4 calibration, 5 memory (EEPROM)
inline FakeDevice pci6221() {
  FakeDevice d;
  d.subdevices = {
      {COMEDI_SUBD_AI,
       SDF_READABLE | SDF_GROUND | SDF_COMMON | SDF_DIFF | SDF_OTHER | SDF_CMD |
           SDF_SOFT_CALIBRATED,
       16,
       65535,
       {volts(-10, 10), volts(-5, 5), volts(-1, 1), volts(-0.2, 0.2)}},
      {COMEDI_SUBD_AO,
       SDF_WRITABLE | SDF_GROUND | SDF_CMD | SDF_SOFT_CALIBRATED,
       2,
       65535,
       {volts(-10, 10)}},
      {COMEDI_SUBD_DIO, SDF_READABLE | SDF_WRITABLE, 8, 1, {volts(0, 5)}},
      {COMEDI_SUBD_UNUSED, 0, 0, 0, {}},
      {COMEDI_SUBD_CALIB, SDF_WRITABLE | SDF_INTERNAL, 8, 4095, {volts(0, 1)}},
      {COMEDI_SUBD_MEMORY, SDF_READABLE | SDF_INTERNAL, 1024, 255, {volts(0, 1)}},
  };
  d.default_calibration_path = "/var/lib/comedi/calibrations/ni_pcimio_pci-6221_comedi0";
  return d;
}

/// A comedi_calibration_t as comedi_parse_calibration_file would build it, from hand-made
/// polynomials. Owns its storage; calibration() points into it.
class FakeCalibration {
 public:
  /// One setting: subdevice, the channels it covers ({} = all), the ranges ({} = all), and its
  /// to-physical / from-physical polynomials (either may be absent).
  void add(unsigned subdevice, std::vector<unsigned> channels, std::vector<unsigned> ranges,
           const comedi_polynomial_t* to_phys, const comedi_polynomial_t* from_phys) {
    Setting s;
    s.subdevice = subdevice;
    s.channels = std::move(channels);
    s.ranges = std::move(ranges);
    s.has_to = to_phys != nullptr;
    s.has_from = from_phys != nullptr;
    if (s.has_to) s.to = *to_phys;
    if (s.has_from) s.from = *from_phys;
    settings_.push_back(std::move(s));
  }

  comedi_calibration_t* calibration() {
    raw_.clear();
    for (Setting& s : settings_) {
      comedi_calibration_setting_t r{};
      r.subdevice = s.subdevice;
      r.channels = s.channels.empty() ? nullptr : s.channels.data();
      r.num_channels = static_cast<unsigned>(s.channels.size());
      r.ranges = s.ranges.empty() ? nullptr : s.ranges.data();
      r.num_ranges = static_cast<unsigned>(s.ranges.size());
      r.num_arefs = 0;
      r.soft_calibration.to_phys = s.has_to ? &s.to : nullptr;
      r.soft_calibration.from_phys = s.has_from ? &s.from : nullptr;
      raw_.push_back(r);
    }
    cal_.driver_name = driver_.data();
    cal_.board_name = board_.data();
    cal_.settings = raw_.data();
    cal_.num_settings = static_cast<unsigned>(raw_.size());
    return &cal_;
  }

 private:
  struct Setting {
    unsigned subdevice = 0;
    std::vector<unsigned> channels;
    std::vector<unsigned> ranges;
    comedi_polynomial_t to{};
    comedi_polynomial_t from{};
    bool has_to = false;
    bool has_from = false;
  };
  std::vector<Setting> settings_;
  std::vector<comedi_calibration_setting_t> raw_;
  std::string driver_ = "ni_pcimio";
  std::string board_ = "pci-6221";
  comedi_calibration_t cal_{};
};

}  // namespace nanoloop::drivers::daq::daqtest
