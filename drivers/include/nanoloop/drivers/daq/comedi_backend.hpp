#pragma once
// The comedi backend ("comedi"): analog and digital I/O of a DAQ card through comedilib, e.g. the
// National Instruments PCI-6221 (comedi's ni_pcimio driver) that drove the paper 002 stage.
//
// Options (hal::Options keys, as the config's `backend.options` flattens them):
//   device                       device file, default /dev/comedi0
//   calibration                  auto | soft | hard | none               default auto
//   calibration-file             softcal file; default comedilib's path for the board
//   channels[i].name             unique channel name                     (required)
//   channels[i].direction        analog-in | analog-out | digital-in | digital-out  (required)
//   channels[i].subdevice        comedi subdevice index                  (required)
//   channels[i].channel          channel on that subdevice               (required)
//   channels[i].range            range index (analog), default 0
//   channels[i].aref             ground | common | diff | other (analog), default ground
//   channels[i].unit             SI unit, default V (analog) or 1 (digital)
//   channels[i].scale            SI per physical unit (per V; per mA on a current range), default 1
//   channels[i].offset           SI at 0 V, default 0              (si = scale * volts + offset)
//   channels[i].min, .max        valid SI range (analog), default unbounded
//   watchdog.subdevice, .channel optional: a digital output line (DO or DIO subdevice, not used
//                                by a channel) that write_outputs toggles every cycle, a charge
//                                pump for a safety relay (drivers/daq/README.md "Watchdog output")
// Inputs and outputs are numbered in config order among the channels of their direction.
//
// Example, the paper 002 stage on a PCI-6221, x axis (y is AI 1 / AO 1; the full block is in
// drivers/daq/README.md): AI 0 = capacitive sensor, 10 V per 50 um (5e-6 m/V) on the +-10 V
// range, differential; AO 0 = the amplifier input (20 V/V + 100 V), limited to +-5 V:
//   backend:
//     type: comedi
//     options:
//       device: /dev/comedi0
//       channels:
//         - {name: stage.x.position, direction: analog-in, subdevice: 0, channel: 0,
//            range: 0, aref: diff, unit: m, scale: 5.0e-6, min: -50.0e-6, max: 50.0e-6}
//         - {name: stage.x.u, direction: analog-out, subdevice: 1, channel: 0, range: 0,
//            unit: V, min: -5.0, max: 5.0}
//
// open() (outside the loop; throws std::runtime_error naming the channel and what the device
// reports) opens the device and checks every channel: the subdevice exists and has the right
// type (AI, AO, DI/DIO, DO/DIO), the channel number, the range index, maxdata (>= 2 for analog, 1
// for digital), the aref against the subdevice's SDF_GROUND/COMMON/DIFF/OTHER flags; it sets the
// direction of DIO lines, picks each analog channel's conversion and builds the two instruction
// lists and their data buffers. Nothing is allocated after open().
//
// Calibration order per analog channel (comedilib's, see comedi_get_softcal_converter(3)):
//   1. softcal: the polynomial from the calibration file (comedi_soft_calibrate writes it for
//      boards that calibrate in software, SDF_SOFT_CALIBRATED, such as NI M-series like the
//      6221), for this subdevice/channel/range, applied with comedi_to_physical /
//      comedi_from_physical;
//   2. hardcal: comedi_get_hardcal_converter, the nominal linear map of boards that correct in
//      hardware (their caldacs are set by comedi_calibrate, outside nanoloop);
//   3. the range map: comedi_to_phys / comedi_from_phys on the comedi_range.
// `calibration: soft` makes a missing softcal on a soft-calibrated subdevice an error, `hard`
// skips step 1, `none` uses step 3 only. notes() says what each channel got.
//
// One cycle: read_inputs() is one comedi_do_insnlist (an INSN_READ per analog input, an
// INSN_BITS per digital input subdevice and 32-line block); write_outputs() is one more (an
// INSN_WRITE per analog output, an INSN_BITS with the output mask per digital block). No list,
// no call when a direction has no channels.
//  - A raw code at 0 or maxdata (the converter's rails, where comedi_to_phys gives NaN) is
//    status out_of_range with value NaN: a saturated ADC is not a measurement. Other codes are
//    converted, scaled to SI and classified (outside [min, max]: out_of_range, with the value).
//  - comedi_do_insnlist returning -1 or fewer than the list: every channel of an instruction
//    that did not complete is status fault (value NaN) and the call returns io_error, so the
//    loop trips. Nothing is retried; the next cycle runs the same list again.
//  - Outputs: non-finite values are rejected (the line keeps its previous code), values outside
//    [min, max] or outside the comedi range are clamped; both counted in the CycleStatus.
//    Digital outputs write 1 for a value >= 0.5. Before the first write an analog output holds
//    the code of the value nearest 0 within its range (what a rejected first value keeps).
//  - An io_error on write means some lines kept their previous value.
// close() leaves the outputs where they are (the loop writes the safe values before it closes).
//
// Tested (tests/unit/drivers/daq, tests/fuzz/daq) through the ComediCalls seam on a scripted
// PCI-6221: open()'s checks and messages, the calibration order, the instruction lists and the
// call count, conversions against comedi's documented formulas, rails, short and failed lists,
// clamping, digital lines, no allocation over 100000 cycles, and a libFuzzer run over the
// options; an opt-in test on the kernel's comedi_test driver skips (saying why) where there is
// no /dev/comedi0. Not tested: any real board or kernel driver (none on the development
// machines), a real softcal file. Not done: hardware-timed acquisition (comedi commands),
// applying caldacs, counters. Details in drivers/daq/README.md.

#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/drivers/daq/comedi_calls.hpp"
#include "nanoloop/drivers/daq/comedi_config.hpp"
#include "nanoloop/hal/backend.hpp"
#include "nanoloop/hal/registry.hpp"

namespace nanoloop::drivers::daq {

/// How an analog channel's codes become volts (and back); digital channels are `digital`.
enum class Conversion : std::uint8_t { kDigital, kSoftcal, kHardcal, kRange };

[[nodiscard]] std::string_view to_string(Conversion c) noexcept;

/// What open() found for one configured channel (config order).
struct ChannelReport {
  std::string name;
  Conversion conversion = Conversion::kDigital;
  comedi_range range{};  ///< the device's range (analog)
  lsampl_t maxdata = 0;
};

/// Counted on the cycle path; readable from another thread while the loop runs.
struct ComediCounters {
  std::uint64_t reads = 0;
  std::uint64_t read_errors = 0;  ///< reads where an instruction did not complete
  std::uint64_t writes = 0;
  std::uint64_t write_errors = 0;
  int last_read_result = 0;  ///< what comedi_do_insnlist returned last
  int last_write_result = 0;
};

class ComediBackend final : public hal::Backend {
 public:
  /// Design time; the device is not touched until open().
  ComediBackend(ComediConfig config, double sample_period_s, ComediCalls calls = {});
  ~ComediBackend() override;

  [[nodiscard]] std::string_view kind() const noexcept override { return "comedi"; }
  [[nodiscard]] std::span<const hal::ChannelInfo> inputs() const noexcept override {
    return inputs_;
  }
  [[nodiscard]] std::span<const hal::ChannelInfo> outputs() const noexcept override {
    return outputs_;
  }
  [[nodiscard]] double sample_period_s() const noexcept override { return dt_s_; }

  void open() override;
  void close() noexcept override;
  [[nodiscard]] bool is_open() const noexcept override { return dev_ != nullptr; }

  [[nodiscard]] hal::CycleStatus read_inputs(std::span<hal::Sample> samples) noexcept override;
  [[nodiscard]] hal::CycleStatus write_outputs(std::span<const double> values) noexcept override;

  [[nodiscard]] const ComediConfig& config() const noexcept { return config_; }
  /// Per configured channel (config order), what open() found; empty before the first open(),
  /// the channels checked before the failure after a failed one.
  [[nodiscard]] const std::vector<ChannelReport>& channel_reports() const noexcept {
    return reports_;
  }
  /// What open() decided that a person should know (the board, the calibration file, each
  /// channel's conversion, fallbacks), one line each, for the daemon to log.
  [[nodiscard]] const std::vector<std::string>& notes() const noexcept { return notes_; }
  [[nodiscard]] ComediCounters counters() const noexcept;

 private:
  struct AnalogIn;
  struct AnalogOut;
  struct DigitalLine;
  struct BitsBlock;

  struct CalibrationFile;
  /// What the device says about one line.
  struct LineFacts {
    int type = 0;
    int flags = -1;
    lsampl_t maxdata = 0;
  };

  // open(), in this order: the device, every channel checked and added, the watchdog line, the
  // instruction lists, the outputs' initial codes.
  void build(comedi_t* dev);
  [[nodiscard]] int describe_device(comedi_t* dev);  ///< notes the board; the subdevice count
  /// Subdevice exists and has the kind's type, the channel exists.
  [[nodiscard]] LineFacts check_line(comedi_t* dev, int n_subdevices, ChannelKind kind,
                                     unsigned subdevice, unsigned channel,
                                     const std::string& where);
  /// maxdata 1; a DIO line gets its direction.
  void configure_digital(comedi_t* dev, ChannelKind kind, unsigned subdevice, unsigned channel,
                         const LineFacts& facts, const std::string& where);
  void add_digital(comedi_t* dev, const ComediChannelSpec& c, const LineFacts& facts,
                   std::size_t& n_in, std::size_t& n_out);
  /// Range index, range, maxdata, aref.
  [[nodiscard]] comedi_range check_analog(comedi_t* dev, const ComediChannelSpec& c,
                                          const LineFacts& facts);
  void load_calibration(comedi_t* dev, CalibrationFile& cal);
  /// softcal, else hardcal, else the range map (comedi's order), as `calibration` allows.
  [[nodiscard]] Conversion choose_conversion(comedi_t* dev, const ComediChannelSpec& c,
                                             const comedi_range& range, const LineFacts& facts,
                                             CalibrationFile& cal, comedi_polynomial_t& poly);
  void add_analog(comedi_t* dev, const ComediChannelSpec& c, const LineFacts& facts,
                  CalibrationFile& cal, std::size_t& n_in, std::size_t& n_out);
  void build_instruction_lists();
  void set_initial_codes() noexcept;
  void release() noexcept;

  ComediConfig config_;
  double dt_s_;
  ComediCalls calls_;
  std::vector<hal::ChannelInfo> inputs_;
  std::vector<hal::ChannelInfo> outputs_;

  comedi_t* dev_ = nullptr;
  std::vector<ChannelReport> reports_;
  std::vector<std::string> notes_;

  // Built by open(), sized once; the cycle only reads and writes through them.
  std::vector<AnalogIn> ai_;
  std::vector<AnalogOut> ao_;
  std::vector<DigitalLine> di_;
  std::vector<DigitalLine> do_;
  std::vector<BitsBlock> di_blocks_;
  std::vector<BitsBlock> do_blocks_;
  std::vector<comedi_insn> read_insns_;
  std::vector<comedi_insn> write_insns_;
  std::vector<lsampl_t> read_data_;
  std::vector<lsampl_t> write_data_;
  comedi_insnlist read_list_{};
  comedi_insnlist write_list_{};
  std::size_t watchdog_block_ = 0;  ///< its BitsBlock in do_blocks_
  lsampl_t watchdog_bit_ = 0;
  bool watchdog_level_ = false;  ///< the level of the last write

  std::atomic<std::uint64_t> reads_{0};
  std::atomic<std::uint64_t> read_errors_{0};
  std::atomic<std::uint64_t> writes_{0};
  std::atomic<std::uint64_t> write_errors_{0};
  std::atomic<int> last_read_result_{0};
  std::atomic<int> last_write_result_{0};
};

/// The registry entry for "comedi" (real comedilib, or the given table).
[[nodiscard]] std::unique_ptr<hal::Backend> make_comedi_backend(const hal::Options& options,
                                                                const hal::BackendContext& context,
                                                                const ComediCalls& calls = {});

/// Registers "comedi" on the real comedilib.
void add_comedi_backend(hal::BackendRegistry& registry);
/// Registers "comedi" on a given call table (tests, a daemon run against a scripted device).
void add_comedi_backend(hal::BackendRegistry& registry, const ComediCalls& calls);

}  // namespace nanoloop::drivers::daq
