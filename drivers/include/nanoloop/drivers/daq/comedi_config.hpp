#pragma once
// What the comedi backend is told to use: the device file, how to calibrate, and per channel the
// comedi address (subdevice, channel, range index, analog reference) and the SI view of it. Read
// from hal::Options (the flat key/value form of the config's `backend.options`); the keys are
// listed in comedi_backend.hpp and drivers/daq/README.md.
//
// Parsing checks what can be checked without the device (types, required keys, unique names,
// min < max, one writer per output line, unknown keys); open() checks the rest against what the
// device reports. Design-time only: allocates, throws hal::OptionError naming the key.

#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/hal/options.hpp"

namespace nanoloop::drivers::daq {

enum class ChannelKind : std::uint8_t {
  kAnalogIn,    ///< COMEDI_SUBD_AI, one INSN_READ per cycle
  kAnalogOut,   ///< COMEDI_SUBD_AO, one INSN_WRITE per cycle
  kDigitalIn,   ///< COMEDI_SUBD_DI or _DIO (configured as input at open), read with INSN_BITS
  kDigitalOut,  ///< COMEDI_SUBD_DO or _DIO (configured as output at open), written with INSN_BITS
};

/// comedi's analog reference (AREF_GROUND ... AREF_OTHER); a DAQ card calls them RSE, NRSE, DIFF.
enum class Aref : std::uint8_t { kGround, kCommon, kDiff, kOther };

/// Which conversion open() may choose, in comedi's calibration order (see comedi_backend.hpp).
enum class CalibrationMode : std::uint8_t {
  kAutomatic,  ///< softcal where the calibration file has it, else hardcal, else the range map
  kSoft,       ///< as kAutomatic, but a kSoft-calibrated subdevice without softcal fails open()
  kHard,       ///< ignore calibration files: hardcal, else the range map
  kNone,       ///< comedi_to_phys / comedi_from_phys on the nominal range only
};

[[nodiscard]] std::string_view to_string(ChannelKind k) noexcept;
[[nodiscard]] std::string_view to_string(Aref a) noexcept;
[[nodiscard]] std::string_view to_string(CalibrationMode m) noexcept;
[[nodiscard]] constexpr bool is_analog(ChannelKind k) noexcept {
  return k == ChannelKind::kAnalogIn || k == ChannelKind::kAnalogOut;
}
[[nodiscard]] constexpr bool is_input(ChannelKind k) noexcept {
  return k == ChannelKind::kAnalogIn || k == ChannelKind::kDigitalIn;
}

struct ComediChannelSpec {
  std::string name;  ///< unique within the backend: "stage.x.position"
  ChannelKind kind = ChannelKind::kAnalogIn;
  unsigned subdevice = 0;
  unsigned channel = 0;
  unsigned range = 0;  ///< index into the channel's range table (analog only)
  Aref aref = Aref::kGround;
  std::string unit;  ///< SI unit of the value nanoloop sees; "V" (analog), "1" (digital)
  /// si = scale * physical + offset, physical in the comedi range's unit (V, or mA on a current
  /// range). Analog only; a digital channel is 0 or 1.
  double scale = 1.0;
  double offset = 0.0;
  /// Valid SI range: inputs outside it are out_of_range, outputs are clamped to it. A digital
  /// channel is always [0, 1].
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  std::size_t index = 0;  ///< position in channels[], for messages
};

/// The watchdog output: one digital line, not a channel the loop sees, that write_outputs
/// toggles every cycle (a square wave at half the loop rate, LinuxCNC's "charge pump"). A safety
/// relay behind a charge-pump detector holds only while the line keeps toggling: a dead process,
/// a stalled loop or a closed backend leave it at a steady level, and the relay drops.
struct WatchdogSpec {
  bool enabled = false;
  unsigned subdevice = 0;  ///< a DO or DIO subdevice
  unsigned channel = 0;
};

struct ComediConfig {
  std::string device = "/dev/comedi0";
  CalibrationMode calibration = CalibrationMode::kAutomatic;
  /// Calibration file for softcal; empty: comedilib's default path for the board
  /// (comedi_get_default_calibration_path, where comedi_soft_calibrate writes).
  std::string calibration_file;
  std::vector<ComediChannelSpec> channels;  ///< in config order
  WatchdogSpec watchdog;                    ///< keys watchdog.subdevice, watchdog.channel
};

/// Reads and validates a ComediConfig, rejecting unknown keys. Throws hal::OptionError naming the
/// key ("channels[2].aref: ...").
[[nodiscard]] ComediConfig comedi_config_from_options(const hal::Options& options);

/// "channel \"stage.x.position\" (channels[0], analog-in, subdevice 0 channel 0)": how open() and
/// the notes name a channel.
[[nodiscard]] std::string describe(const ComediChannelSpec& c);

}  // namespace nanoloop::drivers::daq
