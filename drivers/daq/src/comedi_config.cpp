#include "nanoloop/drivers/daq/comedi_config.hpp"

#include <map>
#include <utility>

namespace nanoloop::drivers::daq {

using hal::OptionError;
using hal::OptionReader;

std::string_view to_string(ChannelKind k) noexcept {
  switch (k) {
    case ChannelKind::kAnalogIn:
      return "analog-in";
    case ChannelKind::kAnalogOut:
      return "analog-out";
    case ChannelKind::kDigitalIn:
      return "digital-in";
    case ChannelKind::kDigitalOut:
      return "digital-out";
  }
  return "?";
}

std::string_view to_string(Aref a) noexcept {
  switch (a) {
    case Aref::kGround:
      return "ground";
    case Aref::kCommon:
      return "common";
    case Aref::kDiff:
      return "diff";
    case Aref::kOther:
      return "other";
  }
  return "?";
}

std::string_view to_string(CalibrationMode m) noexcept {
  switch (m) {
    case CalibrationMode::kAutomatic:
      return "auto";
    case CalibrationMode::kSoft:
      return "soft";
    case CalibrationMode::kHard:
      return "hard";
    case CalibrationMode::kNone:
      return "none";
  }
  return "?";
}

std::string describe(const ComediChannelSpec& c) {
  return "channel \"" + c.name + "\" (channels[" + std::to_string(c.index) + "], " +
         std::string(to_string(c.kind)) + ", subdevice " + std::to_string(c.subdevice) +
         " channel " + std::to_string(c.channel) + ")";
}

namespace {

ChannelKind kind_from(const std::string& s) {
  if (s == "analog-in") return ChannelKind::kAnalogIn;
  if (s == "analog-out") return ChannelKind::kAnalogOut;
  if (s == "digital-in") return ChannelKind::kDigitalIn;
  return ChannelKind::kDigitalOut;
}

Aref aref_from(const std::string& s) {
  if (s == "ground") return Aref::kGround;
  if (s == "common") return Aref::kCommon;
  if (s == "diff") return Aref::kDiff;
  return Aref::kOther;
}

CalibrationMode calibration_from(const std::string& s) {
  if (s == "auto") return CalibrationMode::kAutomatic;
  if (s == "soft") return CalibrationMode::kSoft;
  if (s == "hard") return CalibrationMode::kHard;
  return CalibrationMode::kNone;
}

// comedi's chanspec packs the channel in 16 bits and the range index in 8 (CR_PACK).
constexpr std::int64_t kMaxChannel = 0xffff;
constexpr std::int64_t kMaxRange = 0xff;
constexpr std::int64_t kMaxSubdevice = 0xffff;

ComediChannelSpec read_channel(const OptionReader& c, std::size_t index) {
  ComediChannelSpec s;
  s.index = index;
  for (const char* k : {"name", "direction", "subdevice", "channel"}) {
    if (!c.has(k)) throw OptionError(c.full_key(k), "missing (required for every channel)");
  }
  s.name = c.required_string("name");
  if (s.name.empty()) throw OptionError(c.full_key("name"), "must not be empty");
  s.kind = kind_from(
      c.choice("direction", "", {"analog-in", "analog-out", "digital-in", "digital-out"}));
  s.subdevice = static_cast<unsigned>(c.integer("subdevice", 0, 0, kMaxSubdevice));
  s.channel = static_cast<unsigned>(c.integer("channel", 0, 0, kMaxChannel));
  if (is_analog(s.kind)) {
    s.range = static_cast<unsigned>(c.integer("range", 0, 0, kMaxRange));
    s.aref = aref_from(c.choice("aref", "ground", {"ground", "common", "diff", "other"}));
    s.unit = c.string("unit", "V");
    s.scale = c.number("scale", 1.0);
    if (s.scale == 0.0) throw OptionError(c.full_key("scale"), "must not be 0 (SI per volt)");
    s.offset = c.number("offset", 0.0);
    s.min = c.number("min", s.min);
    s.max = c.number("max", s.max);
    if (!(s.min < s.max))
      throw OptionError(c.full_key(c.has("max") ? "max" : "min"),
                        "the valid range needs min < max (min " + std::to_string(s.min) + ", max " +
                            std::to_string(s.max) + ")");
  } else {
    for (const char* k : {"range", "aref", "scale", "offset", "min", "max"}) {
      if (c.has(k))
        throw OptionError(c.full_key(k),
                          "only analog channels take it (a digital channel is 0 or 1)");
    }
    s.unit = c.string("unit", "1");
    s.min = 0.0;
    s.max = 1.0;
  }
  return s;
}

}  // namespace

ComediConfig comedi_config_from_options(const hal::Options& options) {
  const OptionReader r(options);
  ComediConfig c;
  c.device = r.string("device", c.device);
  if (c.device.empty()) throw OptionError("device", "must not be empty (e.g. /dev/comedi0)");
  c.calibration =
      calibration_from(r.choice("calibration", "auto", {"auto", "soft", "hard", "none"}));
  c.calibration_file = r.string("calibration-file", "");
  const std::size_t n = r.list_size("channels");
  if (n == 0)
    throw OptionError("channels", "missing: at least one channel (channels[0].name, ...)");
  std::map<std::string, std::size_t> names;
  // One writer per output line: two channels writing the same line would fight every cycle. A
  // DIO line is an input or an output (open() sets its direction), not both.
  using Line = std::pair<unsigned, unsigned>;  // subdevice, channel
  std::map<Line, std::size_t> written;
  std::map<Line, std::size_t> digital_read;
  for (std::size_t i = 0; i < n; ++i) {
    const OptionReader e = r.element("channels", i);
    ComediChannelSpec s = read_channel(e, i);
    if (const auto [it, fresh] = names.emplace(s.name, i); !fresh)
      throw OptionError(e.full_key("name"), "\"" + s.name + "\" is already channels[" +
                                                std::to_string(it->second) + "]");
    const Line line{s.subdevice, s.channel};
    const std::string where =
        "subdevice " + std::to_string(s.subdevice) + " channel " + std::to_string(s.channel);
    auto named = [&](std::size_t j) {
      return "channels[" + std::to_string(j) + "] (\"" + c.channels[j].name + "\")";
    };
    if (!is_input(s.kind)) {
      if (const auto [it, fresh] = written.emplace(line, i); !fresh)
        throw OptionError(e.full_key("channel"),
                          where + " is already written by " + named(it->second));
    }
    const auto in = digital_read.find(line);
    if (s.kind == ChannelKind::kDigitalOut && in != digital_read.end())
      throw OptionError(e.full_key("channel"), where + " is already the digital input " +
                                                   named(in->second) +
                                                   ": a line is an input or an output");
    if (s.kind == ChannelKind::kDigitalIn) {
      const auto out = written.find(line);
      if (out != written.end() && c.channels[out->second].kind == ChannelKind::kDigitalOut)
        throw OptionError(e.full_key("channel"), where + " is already the digital output " +
                                                     named(out->second) +
                                                     ": a line is an input or an output");
      digital_read.emplace(line, i);
    }
    c.channels.push_back(std::move(s));
  }
  const OptionReader w = r.child("watchdog");
  if (w.has("subdevice") || w.has("channel")) {
    for (const char* k : {"subdevice", "channel"})
      if (!w.has(k))
        throw OptionError(w.full_key(k), "missing: the watchdog line needs subdevice and channel");
    c.watchdog.enabled = true;
    c.watchdog.subdevice = static_cast<unsigned>(w.integer("subdevice", 0, 0, kMaxSubdevice));
    c.watchdog.channel = static_cast<unsigned>(w.integer("channel", 0, 0, kMaxChannel));
    const Line line{c.watchdog.subdevice, c.watchdog.channel};
    for (const auto* used : {&written, &digital_read}) {
      if (const auto it = used->find(line); it != used->end())
        throw OptionError(w.full_key("channel"),
                          "subdevice " + std::to_string(line.first) + " channel " +
                              std::to_string(line.second) + " is already channels[" +
                              std::to_string(it->second) + "] (\"" + c.channels[it->second].name +
                              "\"): the watchdog needs a line of its own");
    }
  }
  r.finish();
  return c;
}

}  // namespace nanoloop::drivers::daq
