#include "nanoloop/drivers/can/config.hpp"

#include <linux/can.h>
#include <net/if.h>

#include <array>
#include <charconv>
#include <cmath>
#include <string>

#include "nanoloop/drivers/can/canopen.hpp"

namespace nanoloop::drivers::can {

using hal::OptionError;
using hal::OptionReader;

namespace {

constexpr std::size_t kMaxKernelFilters = 512;  // CAN_RAW_FILTER_MAX in net/can/raw.c

std::string hex(std::uint64_t v) {
  std::array<char, 24> b{};
  const auto r = std::to_chars(b.data(), b.data() + b.size(), v, 16);
  return "0x" + std::string(b.data(), r.ptr);
}

// An integer option that may be written in hex (0x...) and may be negative: CAN ids and raw
// codes are hex in every data sheet. OptionReader::integer takes decimal only.
std::optional<std::int64_t> read_int(const OptionReader& r, const std::string& key, std::int64_t lo,
                                     std::int64_t hi) {
  if (!r.has(key)) return std::nullopt;
  const std::string text = r.string(key, "");
  std::string_view s = text;
  bool negative = false;
  if (!s.empty() && (s.front() == '-' || s.front() == '+')) {
    negative = s.front() == '-';
    s.remove_prefix(1);
  }
  int base = 10;
  if (s.size() > 2 && s[0] == '0' && (s[1] == 'x' || s[1] == 'X')) {
    base = 16;
    s.remove_prefix(2);
  }
  std::uint64_t magnitude = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), magnitude, base);
  const bool parsed = !s.empty() && ec == std::errc() && ptr == s.data() + s.size();
  constexpr std::uint64_t kMaxMagnitude = std::uint64_t{1} << 63;
  if (!parsed || magnitude > kMaxMagnitude || (!negative && magnitude == kMaxMagnitude))
    throw OptionError(r.full_key(key), "\"" + text + "\" is not an integer (decimal or 0x hex)");
  const std::int64_t v =
      negative ? static_cast<std::int64_t>(0u - magnitude) : static_cast<std::int64_t>(magnitude);
  if (v < lo || v > hi)
    throw OptionError(r.full_key(key), text + " must lie in [" + std::to_string(lo) + ", " +
                                           std::to_string(hi) + "]");
  return v;
}

std::optional<std::uint64_t> read_code(const OptionReader& r, const std::string& key) {
  const auto v = read_int(r, key, std::numeric_limits<std::int64_t>::min(),
                          std::numeric_limits<std::int64_t>::max());
  if (!v) return std::nullopt;
  return static_cast<std::uint64_t>(*v);
}

SignalConfig read_signal(const OptionReader& c) {
  SignalConfig s;
  s.name = c.required_string("name");
  s.unit = c.string("unit", "");
  s.field.byte = static_cast<std::uint8_t>(c.integer("byte", 0, 0, 63));
  s.field.bit = static_cast<std::uint8_t>(c.integer("bit", 0, 0, 7));
  if (c.has("bits") && c.has("bytes"))
    throw OptionError(c.full_key("bytes"), "give the width once, as bits or as bytes");
  if (c.has("bits")) {
    s.field.bits = static_cast<std::uint8_t>(c.integer("bits", 8, 1, 64));
  } else if (c.has("bytes")) {
    s.field.bits = static_cast<std::uint8_t>(8 * c.integer("bytes", 1, 1, 8));
  } else {
    throw OptionError(c.full_key("bits"), "missing: the field width (bits: 1..64 or bytes: 1..8)");
  }
  const bool is_float = c.boolean("float", false);
  if (is_float && c.has("signed"))
    throw OptionError(c.full_key("signed"), "a float field has no signedness to choose");
  const bool is_signed = c.boolean("signed", false);
  s.field.type = is_float ? FieldType::kIeeeFloat
                          : (is_signed ? FieldType::kSignedInteger : FieldType::kUnsignedInteger);
  s.field.endian =
      c.choice("endian", "little", {"little", "big"}) == "big" ? Endian::kBig : Endian::kLittle;
  s.scaling.si_per_raw = c.number("scale", 1.0);
  s.scaling.si_offset = c.number("offset", 0.0);
  s.raw_min = read_code(c, "raw-min");
  s.raw_max = read_code(c, "raw-max");
  if (c.has("min")) s.min = c.number("min", 0.0);
  if (c.has("max")) s.max = c.number("max", 0.0);
  return s;
}

struct PdoName {
  const char* name;
  bool transmit;  // TPDO: the node transmits, nanoloop receives
  int n;
};
constexpr std::array<PdoName, 8> kPdos{{{"tpdo1", true, 1},
                                        {"tpdo2", true, 2},
                                        {"tpdo3", true, 3},
                                        {"tpdo4", true, 4},
                                        {"rpdo1", false, 1},
                                        {"rpdo2", false, 2},
                                        {"rpdo3", false, 3},
                                        {"rpdo4", false, 4}}};

FrameConfig read_frame(const OptionReader& f) {
  FrameConfig fr;
  fr.extended = f.boolean("extended", false);
  if (const auto n = read_int(f, "node", canopen::kMinNode, canopen::kMaxNode))
    fr.node = static_cast<std::uint8_t>(*n);
  std::optional<hal::Direction> implied;
  if (f.has("pdo")) {
    if (f.has("id"))
      throw OptionError(f.full_key("pdo"), "give either id or pdo (pdo implies the CiA 301 id)");
    std::vector<std::string> names;
    for (const PdoName& p : kPdos) names.emplace_back(p.name);
    const std::string pdo = f.choice("pdo", "", names);
    if (fr.node == 0)
      throw OptionError(f.full_key("node"), "missing: pdo: " + pdo + " needs the node id (1..127)");
    if (fr.extended)
      throw OptionError(f.full_key("extended"), "CiA 301 default PDO COB-IDs are 11-bit");
    for (const PdoName& p : kPdos) {
      if (pdo != p.name) continue;
      fr.id = p.transmit ? canopen::tpdo_cob_id(p.n, fr.node) : canopen::rpdo_cob_id(p.n, fr.node);
      implied = p.transmit ? hal::Direction::kInput : hal::Direction::kOutput;
    }
  } else {
    const auto id = read_int(f, "id", 0, fr.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    if (!id)
      throw OptionError(f.full_key("id"),
                        "missing: the CAN id (or pdo: tpdo1..4 / rpdo1..4 with node)");
    fr.id = static_cast<std::uint32_t>(*id);
  }
  if (f.has("direction") || !implied) {
    const std::string d = f.choice("direction", "", {"input", "output"});
    const hal::Direction dir = d == "input" ? hal::Direction::kInput : hal::Direction::kOutput;
    if (implied && dir != *implied)
      throw OptionError(f.full_key("direction"),
                        d + " contradicts pdo (a TPDO is an input, an RPDO an output)");
    fr.direction = dir;
  } else {
    fr.direction = *implied;
  }
  if (f.has("length")) fr.length = static_cast<std::uint8_t>(f.integer("length", 8, 0, 64));
  fr.fd = f.boolean("fd", false);
  fr.brs = f.boolean("brs", false);
  if (fr.direction == hal::Direction::kInput) {
    if (!f.has("deadline-s"))
      throw OptionError(f.full_key("deadline-s"),
                        "missing: an input frame needs the age [s] after which it is stale");
    fr.deadline_s = f.positive("deadline-s", 0.0);
    if (f.has("divisor"))
      throw OptionError(f.full_key("divisor"), "only output frames have a send divisor");
  } else {
    if (f.has("deadline-s"))
      throw OptionError(f.full_key("deadline-s"), "only input frames have a deadline");
    fr.divisor = static_cast<std::uint32_t>(f.integer("divisor", 1, 1, 1000000));
  }
  const std::size_t nc = f.list_size("channels");
  if (nc == 0)
    throw OptionError(f.full_key("channels"), "missing: a frame maps one or more channels");
  for (std::size_t j = 0; j < nc; ++j) fr.signals.push_back(read_signal(f.element("channels", j)));
  return fr;
}

std::string frame_key(std::size_t i) { return "frames[" + std::to_string(i) + "]"; }
std::string signal_key(std::size_t i, std::size_t j) {
  return frame_key(i) + ".channels[" + std::to_string(j) + "]";
}

std::uint32_t rx_key(std::uint32_t id, bool extended) {
  return extended ? (id | CAN_EFF_FLAG) : id;
}

std::string id_text(std::uint32_t key) {
  return hex(key & CAN_EFF_MASK) + ((key & CAN_EFF_FLAG) != 0 ? " (29-bit)" : "");
}

// Which payload bits a field occupies: bit 8 b + k of the payload is bit k of byte b.
void mark_bits(const Field& f, std::array<std::uint64_t, 8>& used, bool& overlap) {
  const std::size_t n = f.container_bytes();
  for (unsigned p = 0; p < f.bits; ++p) {
    const unsigned cbit = f.bit + p;  // bit in the container, 0 = least significant
    const std::size_t from_lsb = cbit / 8u;
    const std::size_t byte = f.byte + (f.endian == Endian::kLittle ? from_lsb : n - 1u - from_lsb);
    const std::size_t abs = 8u * byte + cbit % 8u;
    const std::uint64_t m = std::uint64_t{1} << (abs % 64u);
    if ((used[abs / 64u] & m) != 0) overlap = true;
    used[abs / 64u] |= m;
  }
}

}  // namespace

bool is_fd_length(std::size_t n) noexcept {
  return n <= 8 || n == 12 || n == 16 || n == 20 || n == 24 || n == 32 || n == 48 || n == 64;
}

std::size_t round_up_fd_length(std::size_t n) noexcept {
  for (std::size_t l = n; l < 64; ++l)
    if (is_fd_length(l)) return l;
  return 64;
}

namespace {

// The ids the receive side listens to (rx) and the ones nanoloop sends (tx), each with what it
// is, for the conflict messages.
using IdList = std::vector<std::pair<std::uint32_t, std::string>>;

// The backend-wide keys: interface, rates, receive bounds, SYNC.
void validate_bus(const SocketCanConfig& c) {
  if (c.interface.empty() || c.interface.size() >= IFNAMSIZ)
    throw OptionError("interface", "\"" + c.interface + "\" must be 1.." +
                                       std::to_string(IFNAMSIZ - 1) + " characters");
  if (!c.fd && c.data_bitrate != 0)
    throw OptionError("data-bitrate", "is a CAN FD setting: set fd: true or drop it");
  if (!(c.rx_budget_s >= 0.0) || !std::isfinite(c.rx_budget_s))
    throw OptionError("rx-budget-s", "must be finite and >= 0");
  if (c.rx_max_frames < 1) throw OptionError("rx-max-frames", "must be >= 1");
  if (c.sync.id > CAN_SFF_MASK)
    throw OptionError("sync.id", hex(c.sync.id) + " is not an 11-bit id");
  if (c.sync.divisor < 1) throw OptionError("sync.divisor", "must be >= 1");
  if (c.sync.counter_overflow != 0 && (c.sync.counter_overflow < canopen::kMinSyncOverflow ||
                                       c.sync.counter_overflow > canopen::kMaxSyncOverflow))
    throw OptionError("sync.counter", "must be 0 (no counter) or 2..240 (CiA 301)");
  if (!(c.sdo_timeout_s > 0.0) || !std::isfinite(c.sdo_timeout_s))
    throw OptionError("sdo-timeout-s", "must be finite and > 0");
}

// nanoloop's own heartbeat, and the consumer times the nodes are given for it: the producer id
// is nobody else's, its COB-ID is sent; each node written by SDO sends and receives its SDO ids.
void validate_heartbeat(const SocketCanConfig& c, IdList& rx_ids, IdList& tx_ids) {
  const HeartbeatConfig& h = c.heartbeat;
  if (h.node_id != 0) {
    if (h.node_id < canopen::kMinNode || h.node_id > canopen::kMaxNode)
      throw OptionError("heartbeat.node-id",
                        std::to_string(h.node_id) + " is not a CANopen node id (1..127)");
    for (std::size_t i = 0; i < c.nodes.size(); ++i)
      if (c.nodes[i].id == h.node_id)
        throw OptionError("heartbeat.node-id", std::to_string(h.node_id) + " is nodes[" +
                                                   std::to_string(i) +
                                                   "]: nanoloop needs a node id of its own");
    for (std::size_t i = 0; i < c.frames.size(); ++i)
      if (c.frames[i].node == h.node_id)
        throw OptionError("heartbeat.node-id", std::to_string(h.node_id) + " is the node of " +
                                                   frame_key(i) +
                                                   ": nanoloop needs a node id of its own");
    if (!(h.period_s > 0.0) || !std::isfinite(h.period_s))
      throw OptionError("heartbeat.period-s", "must be finite and > 0");
    if (h.period_s * 1000.0 > 65535.0)
      throw OptionError("heartbeat.period-s", "must be at most 65.535 s (CiA 301 1017h, ms)");
    tx_ids.emplace_back(canopen::heartbeat_cob_id(h.node_id), "heartbeat.node-id");
  }
  for (std::size_t i = 0; i < c.nodes.size(); ++i) {
    const NodeConfig& n = c.nodes[i];
    const std::string key = "nodes[" + std::to_string(i) + "]";
    const double t = n.consumer_heartbeat_s;
    if (!(t >= 0.0) || !std::isfinite(t))
      throw OptionError(key + ".consumer-heartbeat-s", "must be finite and >= 0");
    if (n.consumer_subindex < 1 || n.consumer_subindex > 127)
      throw OptionError(key + ".consumer-subindex",
                        std::to_string(n.consumer_subindex) + " must lie in [1, 127]");
    if (t == 0.0) continue;
    if (h.node_id == 0)
      throw OptionError(key + ".consumer-heartbeat-s",
                        "needs heartbeat.node-id: the node would watch a heartbeat nobody sends");
    const double ms = t * 1000.0;
    if (std::abs(ms - std::round(ms)) > 1e-6 || std::round(ms) < 1.0 || std::round(ms) > 65535.0)
      throw OptionError(
          key + ".consumer-heartbeat-s",
          std::to_string(t) + " s: must be whole milliseconds, 0.001..65.535 s (CiA 301 1016h)");
    if (t < 2.0 * h.period_s)
      throw OptionError(key + ".consumer-heartbeat-s",
                        std::to_string(t) + " s must be at least twice heartbeat.period-s (" +
                            std::to_string(h.period_s) +
                            " s), so one late heartbeat does not disable the drive");
    tx_ids.emplace_back(canopen::sdo_request_cob_id(n.id), key + " SDO request");
    rx_ids.emplace_back(canopen::sdo_response_cob_id(n.id), key + " SDO response");
  }
}

// nodes[i]: ids unique and valid, heartbeat time; their heartbeat and EMCY ids are received.
void validate_nodes(const SocketCanConfig& c, IdList& rx_ids) {
  for (std::size_t i = 0; i < c.nodes.size(); ++i) {
    const NodeConfig& n = c.nodes[i];
    const std::string key = "nodes[" + std::to_string(i) + "]";
    if (n.id < canopen::kMinNode || n.id > canopen::kMaxNode)
      throw OptionError(key + ".id", std::to_string(n.id) + " is not a CANopen node id (1..127)");
    for (std::size_t j = 0; j < i; ++j)
      if (c.nodes[j].id == n.id)
        throw OptionError(key + ".id",
                          std::to_string(n.id) + " is already nodes[" + std::to_string(j) + "]");
    if (!(n.heartbeat_s >= 0.0) || !std::isfinite(n.heartbeat_s))
      throw OptionError(key + ".heartbeat-s", "must be finite and >= 0");
    if (n.heartbeat_s > 0.0)
      rx_ids.emplace_back(canopen::heartbeat_cob_id(n.id), key + " heartbeat");
    if (n.emcy) rx_ids.emplace_back(canopen::emcy_cob_id(n.id), key + " EMCY");
  }
  // A frame's node that is not listed under nodes is watched for EMCY only (FrameCodec): its EMCY
  // id is received too, and conflicts like any other.
  for (std::size_t i = 0; i < c.frames.size(); ++i) {
    const std::uint8_t node = c.frames[i].node;
    if (node < canopen::kMinNode || node > canopen::kMaxNode) continue;  // 0, or refused later
    bool known = false;
    for (const NodeConfig& n : c.nodes) known = known || n.id == node;
    for (std::size_t j = 0; j < i; ++j) known = known || c.frames[j].node == node;
    if (!known) rx_ids.emplace_back(canopen::emcy_cob_id(node), frame_key(i) + ".node EMCY");
  }
}

// A frame's own keys (id width, node, FD settings, deadline/divisor, length); returns the
// longest payload the frame may have.
std::size_t validate_frame(const SocketCanConfig& c, const FrameConfig& f, const std::string& fk) {
  const bool in = f.direction == hal::Direction::kInput;
  if (f.id > (f.extended ? CAN_EFF_MASK : CAN_SFF_MASK))
    throw OptionError(fk + ".id",
                      hex(f.id) + (f.extended ? " is not a 29-bit id"
                                              : " is not an 11-bit id (extended: true?)"));
  if (f.node != 0 && (f.node < canopen::kMinNode || f.node > canopen::kMaxNode))
    throw OptionError(fk + ".node", std::to_string(f.node) + " is not a CANopen node id (1..127)");
  if (f.fd && !c.fd) throw OptionError(fk + ".fd", "needs fd: true for the backend");
  if (f.brs && !f.fd) throw OptionError(fk + ".brs", "bit rate switch is a CAN FD frame setting");
  if (in && !(f.deadline_s > 0.0 && std::isfinite(f.deadline_s)))
    throw OptionError(fk + ".deadline-s", "must be finite and > 0");
  if (!in && f.divisor < 1) throw OptionError(fk + ".divisor", "must be >= 1");
  if (f.signals.empty()) throw OptionError(fk + ".channels", "a frame maps one or more channels");
  const std::size_t max_len = f.fd || (in && c.fd) ? 64u : 8u;
  if (f.length) {
    if (*f.length > max_len)
      throw OptionError(fk + ".length",
                        std::to_string(*f.length) + " bytes do not fit a " +
                            (max_len == 8 ? "classic CAN frame (0..8)" : "CAN FD frame (0..64)"));
    if (!in && f.fd && !is_fd_length(*f.length))
      throw OptionError(fk + ".length", std::to_string(*f.length) +
                                            " is not a CAN FD length (0..8, 12, 16, 20, 24, 32, "
                                            "48, 64)");
  }
  return max_len;
}

// The field's geometry: width, shift, float rules, inside a frame of frame_len bytes.
void validate_field(const Field& fl, std::size_t frame_len, const std::string& sk) {
  if (fl.bits < 1 || fl.bits > 64) throw OptionError(sk + ".bits", "must lie in [1, 64]");
  if (fl.bit > 7) throw OptionError(sk + ".bit", "must lie in [0, 7]");
  if (fl.type == FieldType::kIeeeFloat && !(fl.bits == 32 || fl.bits == 64))
    throw OptionError(sk + ".bits", "a float field is 32 or 64 bits wide");
  if (fl.type == FieldType::kIeeeFloat && fl.bit != 0)
    throw OptionError(sk + ".bit", "a float field starts at bit 0 of its byte");
  if (fl.container_bytes() > 8)
    throw OptionError(sk + ".bits", "bit + bits = " + std::to_string(fl.bit + fl.bits) +
                                        ": a field spans at most 8 bytes");
  if (fl.end() > frame_len)
    throw OptionError(sk + ".byte", "the field ends at byte " + std::to_string(fl.end()) +
                                        ", beyond the frame's " + std::to_string(frame_len) +
                                        " bytes");
}

// The conversion and the ranges: scale/offset, raw codes fitting the field, SI min/max.
void validate_conversion(const SignalConfig& s, const std::string& sk) {
  const Field& fl = s.field;
  if (!(std::isfinite(s.scaling.si_per_raw) && s.scaling.si_per_raw != 0.0))
    throw OptionError(sk + ".scale", "must be finite and non-zero");
  if (!std::isfinite(s.scaling.si_offset)) throw OptionError(sk + ".offset", "must be finite");
  if (fl.type == FieldType::kIeeeFloat && (s.raw_min || s.raw_max))
    throw OptionError(sk + (s.raw_min ? ".raw-min" : ".raw-max"),
                      "a float field has no raw code range (use min/max)");
  const bool sg = fl.is_signed();
  const auto check_fits = [&](const std::optional<std::uint64_t>& code, const char* name) {
    if (code && (code_less(*code, min_code(fl), sg) || code_less(max_code(fl), *code, sg)))
      throw OptionError(sk + "." + name, "does not fit a " +
                                             std::string(sg ? "signed " : "unsigned ") +
                                             std::to_string(fl.bits) + "-bit field");
  };
  check_fits(s.raw_min, "raw-min");
  check_fits(s.raw_max, "raw-max");
  if (s.raw_min && s.raw_max && code_less(*s.raw_max, *s.raw_min, sg))
    throw OptionError(sk + ".raw-max", "must be >= raw-min");
  if (s.min && !std::isfinite(*s.min)) throw OptionError(sk + ".min", "must be finite");
  if (s.max && !std::isfinite(*s.max)) throw OptionError(sk + ".max", "must be finite");
  if (s.min && s.max && *s.max < *s.min) throw OptionError(sk + ".max", "must be >= min");
}

// Frame i's channels: names unique across the backend, fields, conversions, and for outputs
// no two fields sharing a bit.
void validate_signals(const SocketCanConfig& c, std::size_t i, std::size_t max_len,
                      std::vector<std::string>& names) {
  const FrameConfig& f = c.frames[i];
  std::array<std::uint64_t, 8> used{};
  for (std::size_t j = 0; j < f.signals.size(); ++j) {
    const SignalConfig& s = f.signals[j];
    const std::string sk = signal_key(i, j);
    if (s.name.empty()) throw OptionError(sk + ".name", "must not be empty");
    for (const std::string& n : names)
      if (n == s.name) throw OptionError(sk + ".name", "\"" + s.name + "\" is already a channel");
    names.push_back(s.name);
    validate_field(s.field, f.length ? *f.length : max_len, sk);
    validate_conversion(s, sk);
    if (f.direction == hal::Direction::kOutput) {
      bool overlap = false;
      mark_bits(s.field, used, overlap);
      if (overlap) throw OptionError(sk + ".byte", "overlaps another channel of this output frame");
    }
  }
}

// An id is used once: by one frame, and either received or sent.
void claim_id(const FrameConfig& f, const std::string& fk, IdList& rx_ids, IdList& tx_ids) {
  const bool in = f.direction == hal::Direction::kInput;
  const std::uint32_t key = rx_key(f.id, f.extended);
  auto& list = in ? rx_ids : tx_ids;
  auto& other = in ? tx_ids : rx_ids;
  for (const auto& [k, what] : list)
    if (k == key) throw OptionError(fk + ".id", id_text(key) + " is already used by " + what);
  for (const auto& [k, what] : other)
    if (k == key)
      throw OptionError(fk + ".id", id_text(key) + " is already used by " + what +
                                        " (an id is either received or sent)");
  list.emplace_back(key, fk);
}

}  // namespace

void validate_config(const SocketCanConfig& c) {
  validate_bus(c);
  IdList rx_ids;
  IdList tx_ids;
  if (c.sync.enabled) tx_ids.emplace_back(c.sync.id, "sync.id");
  validate_nodes(c, rx_ids);
  validate_heartbeat(c, rx_ids, tx_ids);
  for (const auto& [id, what] : rx_ids)
    if (c.sync.enabled && id == c.sync.id)
      throw OptionError("sync.id", hex(id) + " is already used by " + what +
                                       " (an id is either received or sent)");
  std::vector<std::string> names;
  for (std::size_t i = 0; i < c.frames.size(); ++i) {
    const std::string fk = frame_key(i);
    const std::size_t max_len = validate_frame(c, c.frames[i], fk);
    validate_signals(c, i, max_len, names);
    claim_id(c.frames[i], fk, rx_ids, tx_ids);
  }
  if (names.empty()) throw OptionError("frames", "missing: at least one frame with a channel");
  if (rx_ids.size() > kMaxKernelFilters)
    throw OptionError("frames",
                      std::to_string(rx_ids.size()) +
                          " receive ids need more kernel filters than CAN_RAW takes (512)");
}

SocketCanConfig socketcan_config_from_options(const hal::Options& options) {
  const OptionReader r(options);
  SocketCanConfig c;
  c.interface = r.string("interface", c.interface);
  c.bitrate = r.unsigned_integer("bitrate", 0);
  c.data_bitrate = r.unsigned_integer("data-bitrate", 0);
  c.fd = r.boolean("fd", false);
  c.rx_budget_s = r.non_negative("rx-budget-s", 0.0);
  c.rx_max_frames = static_cast<std::uint32_t>(r.integer("rx-max-frames", 256, 1, 65535));
  c.tx_drop_cycles = static_cast<std::uint32_t>(r.integer("tx-drop-cycles", 2, 0, 1000000));
  const OptionReader s = r.child("sync");
  c.sync.enabled = s.boolean("enabled", false);
  if (const auto id = read_int(s, "id", 0, CAN_SFF_MASK))
    c.sync.id = static_cast<std::uint32_t>(*id);
  c.sync.divisor = static_cast<std::uint32_t>(s.integer("divisor", 1, 1, 1000000));
  c.sync.counter_overflow = static_cast<std::uint8_t>(s.integer("counter", 0, 0, 240));
  c.sdo_timeout_s = r.positive("sdo-timeout-s", c.sdo_timeout_s);
  const OptionReader h = r.child("heartbeat");
  if (const auto id = read_int(h, "node-id", canopen::kMinNode, canopen::kMaxNode))
    c.heartbeat.node_id = static_cast<std::uint8_t>(*id);
  if (h.has("period-s") && c.heartbeat.node_id == 0)
    throw OptionError(h.full_key("period-s"),
                      "needs heartbeat.node-id (nanoloop's own node id, 1..127)");
  c.heartbeat.period_s = h.positive("period-s", c.heartbeat.period_s);
  const std::size_t nn = r.list_size("nodes");
  for (std::size_t i = 0; i < nn; ++i) {
    const OptionReader n = r.element("nodes", i);
    NodeConfig node;
    const auto id = read_int(n, "id", canopen::kMinNode, canopen::kMaxNode);
    if (!id) throw OptionError(n.full_key("id"), "missing: the node id (1..127)");
    node.id = static_cast<std::uint8_t>(*id);
    node.heartbeat_s = n.non_negative("heartbeat-s", 0.0);
    node.emcy = n.boolean("emcy", true);
    node.consumer_heartbeat_s = n.non_negative("consumer-heartbeat-s", 0.0);
    node.consumer_subindex = static_cast<std::uint8_t>(n.integer("consumer-subindex", 1, 1, 127));
    c.nodes.push_back(node);
  }
  const std::size_t nf = r.list_size("frames");
  for (std::size_t i = 0; i < nf; ++i) c.frames.push_back(read_frame(r.element("frames", i)));
  r.finish();
  validate_config(c);
  return c;
}

double frame_bit_times(std::size_t payload, bool extended, bool fd, bool brs, std::uint64_t bitrate,
                       std::uint64_t data_bitrate) noexcept {
  const auto n = static_cast<double>(payload);
  if (!fd) {
    // Classic frame: g + 8 n + 13 + floor((g + 8 n - 1) / 4) bit times, g = 34 (11-bit id) or 54
    // (29-bit id): the worst case with stuff bits, intermission included (Davis, Burns, Bril,
    // Lukkien 2007, "Controller Area Network (CAN) schedulability analysis", eq (3)).
    const double g = extended ? 54.0 : 34.0;
    return g + 8.0 * n + 13.0 + std::floor((g + 8.0 * n - 1.0) / 4.0);
  }
  // CAN FD, an estimate (ISO 11898-1:2015 frame layout): the arbitration phase (SOF, id, RRS,
  // IDE, FDF, res, BRS: 17 or 36 bits, plus up to a fifth for stuffing) and the end (ACK, EOF,
  // intermission: 12 bits) at the nominal rate; the data phase (ESI, DLC, data, stuff count,
  // CRC 17 or 21 with fixed stuff bits, CRC delimiter: 8 n + 28 or 33 bits, plus a quarter) at
  // the data rate when the bit rate switches.
  const double arbitration = (extended ? 36.0 : 17.0) * 1.2 + 12.0;
  const double data = (8.0 * n + (payload > 16 ? 33.0 : 28.0)) * 1.25;
  const double ratio = brs && data_bitrate > 0 && bitrate > 0
                           ? static_cast<double>(bitrate) / static_cast<double>(data_bitrate)
                           : 1.0;
  return arbitration + data * ratio;
}

double own_bus_load(const SocketCanConfig& c, double sample_period_s) noexcept {
  if (c.bitrate == 0 || !(sample_period_s > 0.0)) return 0.0;
  double bits_per_s = 0.0;
  for (const FrameConfig& f : c.frames) {
    if (f.direction != hal::Direction::kOutput) continue;
    std::size_t len = f.length ? *f.length : 0;
    if (!f.length)
      for (const SignalConfig& s : f.signals) len = std::max(len, s.field.end());
    if (f.fd && !f.length) len = round_up_fd_length(len);
    bits_per_s += frame_bit_times(len, f.extended, f.fd, f.brs, c.bitrate, c.data_bitrate) /
                  (sample_period_s * f.divisor);
  }
  if (c.sync.enabled)
    bits_per_s +=
        frame_bit_times(c.sync.counter_overflow != 0 ? 1 : 0, false, false, false, c.bitrate, 0) /
        (sample_period_s * c.sync.divisor);
  return bits_per_s / static_cast<double>(c.bitrate);
}

}  // namespace nanoloop::drivers::can
