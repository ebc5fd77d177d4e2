#include "nanoloop/drivers/can/frame_codec.hpp"

#include <linux/can.h>
#include <linux/can/error.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

namespace nanoloop::drivers::can {

std::string_view canopen::to_string(NmtState s) noexcept {
  switch (s) {
    case NmtState::kBootUp:
      return "boot-up";
    case NmtState::kStopped:
      return "stopped";
    case NmtState::kOperational:
      return "operational";
    case NmtState::kPreOperational:
      return "pre-operational";
    case NmtState::kUnknown:
      return "unknown";
  }
  return "?";
}

std::string_view canopen::sdo_abort_text(std::uint32_t code) noexcept {
  switch (code) {
    case 0x05040000:
      return "SDO protocol timed out";
    case 0x06010002:
      return "attempt to write a read-only object";
    case 0x06020000:
      return "object does not exist in the object dictionary";
    case 0x06090011:
      return "sub-index does not exist";
    case 0x06090030:
      return "invalid value for parameter (download only)";
    case 0x06040043:
      return "general parameter incompatibility";
    case 0x08000020:
      return "data cannot be transferred or stored to the application";
    case 0x08000022:
      return "data cannot be transferred or stored because of the present device state";
    default:
      return "";
  }
}

namespace {

constexpr std::size_t kDataOffset = 8;  // offsetof(can_frame, data) == offsetof(canfd_frame, data)
static_assert(sizeof(can_frame) == kClassicRecord && sizeof(canfd_frame) == kFdRecord);
static_assert(offsetof(can_frame, data) == kDataOffset &&
              offsetof(canfd_frame, data) == kDataOffset);

std::int64_t to_ns(double s) noexcept {
  const double ns = std::round(s * 1e9);
  return ns >= 9.2e18 ? std::numeric_limits<std::int64_t>::max() : static_cast<std::int64_t>(ns);
}

std::size_t fields_end(const FrameConfig& f) {
  std::size_t end = 0;
  for (const SignalConfig& s : f.signals) end = std::max(end, s.field.end());
  return end;
}

hal::Range default_range(const SignalConfig& s, hal::Direction dir, std::uint64_t lo,
                         std::uint64_t hi) {
  double a = 0.0;
  double b = 0.0;
  if (s.field.type == FieldType::kIeeeFloat) {
    if (dir == hal::Direction::kInput || s.field.bits == 64) return {};
    // An output binary32 field holds up to FLT_MAX; beyond it the value would be infinite.
    a = s.scaling.to_si(-static_cast<double>(std::numeric_limits<float>::max()));
    b = s.scaling.to_si(static_cast<double>(std::numeric_limits<float>::max()));
  } else {
    a = s.scaling.to_si(code_value(lo, s.field));
    b = s.scaling.to_si(code_value(hi, s.field));
  }
  hal::Range r{std::min(a, b), std::max(a, b)};
  if (!std::isfinite(r.min)) r.min = -std::numeric_limits<double>::infinity();
  if (!std::isfinite(r.max)) r.max = std::numeric_limits<double>::infinity();
  return r;
}

void put_u32(std::span<std::uint8_t> b, std::uint32_t v) noexcept { std::memcpy(b.data(), &v, 4); }

}  // namespace

FrameCodec::FrameCodec(const SocketCanConfig& config) : config_(config) {
  validate_config(config_);
  for (const NodeConfig& n : config_.nodes) {
    NodeStatus s;
    s.id = n.id;
    s.heartbeat_s = n.heartbeat_s;
    s.heartbeat_ns = to_ns(n.heartbeat_s);
    s.emcy_watched = n.emcy;
    nodes_.push_back(s);
  }
  // A frame's node need not be listed under nodes: it is then watched for EMCY only.
  const auto node_index = [this](std::uint8_t id) -> int {
    if (id == 0) return -1;
    for (std::size_t k = 0; k < nodes_.size(); ++k)
      if (nodes_[k].id == id) return static_cast<int>(k);
    NodeStatus s;
    s.id = id;
    nodes_.push_back(s);
    return static_cast<int>(nodes_.size() - 1);
  };
  for (std::size_t i = 0; i < config_.frames.size(); ++i) {
    const FrameConfig& f = config_.frames[i];
    const std::uint32_t key = f.extended ? (f.id | CAN_EFF_FLAG) : f.id;
    if (f.direction == hal::Direction::kInput) {
      InFrame fr;
      fr.need = static_cast<std::uint8_t>(f.length ? *f.length : fields_end(f));
      fr.node = node_index(f.node);
      fr.deadline_ns = to_ns(f.deadline_s);
      fr.first = static_cast<std::uint16_t>(in_.size());
      fr.count = static_cast<std::uint16_t>(f.signals.size());
      index_.push_back({key, Slot::kInput, static_cast<std::uint16_t>(in_frames_.size())});
      in_frames_.push_back(fr);
    } else {
      OutFrame fr;
      std::size_t len = f.length ? *f.length : fields_end(f);
      if (f.fd && !f.length) len = round_up_fd_length(len);
      fr.length = static_cast<std::uint8_t>(len);
      fr.divisor = f.divisor;
      fr.node = node_index(f.node);
      fr.rec.size = static_cast<std::uint8_t>(f.fd ? kFdRecord : kClassicRecord);
      put_u32(fr.rec.bytes, key);
      fr.rec.bytes[4] = fr.length;
      if (f.fd) fr.rec.bytes[5] = static_cast<std::uint8_t>(CANFD_FDF | (f.brs ? CANFD_BRS : 0));
      out_frames_.push_back(fr);
    }
    for (const SignalConfig& s : f.signals) {
      Conversion c;
      c.field = s.field;
      c.scaling = s.scaling;
      c.raw_min = s.raw_min.value_or(min_code(s.field));
      c.raw_max = s.raw_max.value_or(max_code(s.field));
      c.range = default_range(s, f.direction, c.raw_min, c.raw_max);
      if (s.min) c.range.min = *s.min;
      if (s.max) c.range.max = *s.max;
      const hal::ChannelInfo info{s.name, f.direction, s.unit, s.scaling, c.range};
      if (f.direction == hal::Direction::kInput) {
        in_.push_back({c, static_cast<std::uint16_t>(in_frames_.size() - 1)});
        in_info_.push_back(info);
      } else {
        out_.push_back({c, static_cast<std::uint16_t>(out_frames_.size() - 1)});
        out_info_.push_back(info);
      }
    }
  }
  for (std::size_t k = 0; k < nodes_.size(); ++k) {
    const auto idx = static_cast<std::uint16_t>(k);
    if (nodes_[k].heartbeat_s > 0.0)
      index_.push_back({canopen::heartbeat_cob_id(nodes_[k].id), Slot::kHeartbeat, idx});
    if (nodes_[k].emcy_watched)
      index_.push_back({canopen::emcy_cob_id(nodes_[k].id), Slot::kEmcy, idx});
  }
  std::sort(index_.begin(), index_.end(),
            [](const RxEntry& a, const RxEntry& b) { return a.key < b.key; });
  // Receive ids are unique: validate_config() refused every conflict, implied EMCY ids included.
  sync_.size = kClassicRecord;
  put_u32(sync_.bytes, config_.sync.id);
  sync_.bytes[4] = config_.sync.counter_overflow != 0 ? 1 : 0;
  heartbeat_.size = kClassicRecord;
  put_u32(heartbeat_.bytes, canopen::heartbeat_cob_id(config_.heartbeat.node_id));
  heartbeat_.bytes[4] = 1;
  heartbeat_.bytes[kDataOffset] = static_cast<std::uint8_t>(canopen::NmtState::kOperational);
  set_heartbeat_divisor(1);
  reset();
}

std::vector<std::uint32_t> FrameCodec::receive_ids() const {
  std::vector<std::uint32_t> ids;
  for (const RxEntry& e : index_) ids.push_back(e.key);
  // open() waits for the SDO answers of the nodes it gives a consumer heartbeat time.
  for (const NodeConfig& n : config_.nodes)
    if (n.consumer_heartbeat_s > 0.0) ids.push_back(canopen::sdo_response_cob_id(n.id));
  return ids;
}

void FrameCodec::reset() noexcept {
  for (InFrame& f : in_frames_) {
    f.last_rx_ns = kNever;
    f.short_fault = false;
  }
  for (InChannel& c : in_) {
    c.value = 0.0;
    c.value_status = hal::SampleStatus::kStale;
  }
  for (NodeStatus& n : nodes_) {
    n.state = canopen::NmtState::kUnknown;
    n.last_heartbeat_ns = kNever;
    n.heartbeats = 0;
    n.heartbeat_ok = !(n.heartbeat_s > 0.0);
    n.emcy_active = false;
    n.last_emcy.reset();
    n.emcy_count = 0;
  }
  stats_ = BusStats{};
  cycle_bus_fault_ = false;
  sync_counter_ = 0;
  reset_outputs();
}

void FrameCodec::reset_outputs() noexcept {
  for (OutFrame& f : out_frames_)
    std::fill(f.rec.bytes.begin() + kDataOffset, f.rec.bytes.end(), 0);
  // The initial value of every output is 0 (clamped into its range), encoded: a record sent
  // before the first pack() carries it, not whatever zero bytes would mean.
  for (OutChannel& c : out_) {
    c.applied = c.conv.range.clamp(0.0);
    const double raw = c.conv.scaling.to_raw(c.applied);
    const std::uint64_t code =
        c.conv.field.type == FieldType::kIeeeFloat
            ? float_code(raw, c.conv.field)
            : nearest_code(raw, c.conv.raw_min, c.conv.raw_max, c.conv.field.is_signed());
    insert_code(payload(out_frames_[c.frame]), c.conv.field, code);
  }
}

const FrameCodec::RxEntry* FrameCodec::find(std::uint32_t key) const noexcept {
  const auto it = std::lower_bound(index_.begin(), index_.end(), key,
                                   [](const RxEntry& e, std::uint32_t k) { return e.key < k; });
  return it != index_.end() && it->key == key ? &*it : nullptr;
}

FrameCodec::Record FrameCodec::on_record(std::span<const std::uint8_t> record,
                                         std::int64_t rx_ns) noexcept {
  ++stats_.records;
  std::size_t max_len = 0;
  if (record.size() == kClassicRecord) {
    max_len = CAN_MAX_DLEN;
  } else if (record.size() == kFdRecord && config_.fd) {
    max_len = CANFD_MAX_DLEN;
  } else {
    ++stats_.bad_records;
    return Record::kBad;
  }
  std::uint32_t can_id = 0;
  std::memcpy(&can_id, record.data(), sizeof can_id);
  const std::size_t len = record[4];
  if (len > max_len || (max_len == CANFD_MAX_DLEN && !is_fd_length(len))) {
    ++stats_.bad_records;
    return Record::kBad;
  }
  const std::span<const std::uint8_t> data = record.subspan(kDataOffset, len);
  if ((can_id & CAN_ERR_FLAG) != 0) {
    on_error_frame(can_id, data);
    return Record::kErrorFrame;
  }
  const std::uint32_t key = (can_id & CAN_EFF_FLAG) != 0 ? ((can_id & CAN_EFF_MASK) | CAN_EFF_FLAG)
                                                         : (can_id & CAN_SFF_MASK);
  const RxEntry* e = (can_id & CAN_RTR_FLAG) != 0 ? nullptr : find(key);
  if (e == nullptr) {
    ++stats_.unmapped;
    return Record::kUnmapped;
  }
  switch (e->slot) {
    case Slot::kInput:
      on_input(in_frames_[e->index], data, rx_ns);
      return Record::kFrame;
    case Slot::kHeartbeat:
      if (data.empty()) break;
      on_heartbeat(nodes_[e->index], data, rx_ns);
      return Record::kHeartbeat;
    case Slot::kEmcy:
      if (data.size() < 2) break;
      on_emcy(nodes_[e->index], data, rx_ns);
      return Record::kEmcy;
  }
  ++stats_.bad_records;  // a heartbeat without its state byte, an EMCY without its code
  return Record::kBad;
}

void FrameCodec::on_input(InFrame& f, std::span<const std::uint8_t> data,
                          std::int64_t rx_ns) noexcept {
  f.last_rx_ns = std::max(f.last_rx_ns, rx_ns);
  if (data.size() < f.need) {
    ++stats_.short_frames;
    f.short_fault = true;
    return;
  }
  ++stats_.frames;
  f.short_fault = false;
  for (std::size_t i = f.first; i < std::size_t{f.first} + f.count; ++i) {
    InChannel& c = in_[i];
    const Conversion& cv = c.conv;
    const std::uint64_t code = extract_code(data, cv.field);
    const double raw = code_value(code, cv.field);
    c.value = cv.scaling.to_si(raw);
    if (cv.field.type == FieldType::kIeeeFloat) {
      c.value_status =
          std::isfinite(raw) ? hal::classify(in_info_[i], c.value) : hal::SampleStatus::kFault;
    } else if (code_less(code, cv.raw_min, cv.field.is_signed()) ||
               code_less(cv.raw_max, code, cv.field.is_signed())) {
      c.value_status = hal::SampleStatus::kOutOfRange;
    } else {
      c.value_status = hal::classify(in_info_[i], c.value);
    }
  }
}

void FrameCodec::on_heartbeat(NodeStatus& n, std::span<const std::uint8_t> data,
                              std::int64_t rx_ns) noexcept {
  ++stats_.heartbeats;
  ++n.heartbeats;
  n.state = canopen::nmt_state_from_byte(data[0]);
  n.last_heartbeat_ns = std::max(n.last_heartbeat_ns, rx_ns);
}

void FrameCodec::on_emcy(NodeStatus& n, std::span<const std::uint8_t> data,
                         std::int64_t rx_ns) noexcept {
  ++stats_.emcy;
  ++n.emcy_count;
  canopen::EmcyRecord r;
  r.code = static_cast<std::uint16_t>(data[0] | (data[1] << 8));  // CiA 301: little endian
  r.error_register = data.size() > 2 ? data[2] : 0;
  for (std::size_t k = 3; k < std::min<std::size_t>(data.size(), 8); ++k)
    r.manufacturer[k - 3] = data[k];
  r.time_ns = rx_ns;
  n.last_emcy = r;
  // "Error reset or no error" (code 0) with an empty error register clears the fault; a set
  // register means other errors are still present (CiA 301 7.2.7.1).
  n.emcy_active = r.code != 0 || r.error_register != 0;
}

void FrameCodec::on_error_frame(std::uint32_t can_id, std::span<const std::uint8_t> data) noexcept {
  ++stats_.error_frames;
  const std::uint32_t cls = can_id & CAN_ERR_MASK;
  stats_.last_error_class = cls;
  stats_.last_error_data = {};
  std::copy(data.begin(),
            data.begin() + static_cast<std::ptrdiff_t>(std::min<std::size_t>(data.size(), 8)),
            stats_.last_error_data.begin());
  bool fault = false;
  if ((cls & CAN_ERR_RESTARTED) != 0) {
    stats_.bus_off = false;
    stats_.error_passive = false;
  }
  if ((cls & CAN_ERR_BUSOFF) != 0) {
    stats_.bus_off = true;
    fault = true;
  }
  if ((cls & CAN_ERR_CRTL) != 0) {
    const std::uint8_t d1 = data.size() > 1 ? data[1] : 0;
    if ((d1 & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)) != 0)
      stats_.error_passive = true;
    if ((d1 & CAN_ERR_CRTL_ACTIVE) != 0) stats_.error_passive = false;
    constexpr std::uint8_t kBenign =
        CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING | CAN_ERR_CRTL_ACTIVE;
    if (d1 == CAN_ERR_CRTL_UNSPEC || (d1 & ~kBenign) != 0) fault = true;
  }
  if ((cls & (CAN_ERR_TX_TIMEOUT | CAN_ERR_ACK | CAN_ERR_TRX)) != 0) fault = true;
  if (fault) {
    ++stats_.fault_error_frames;
    cycle_bus_fault_ = true;
  }
}

bool FrameCodec::take_bus_fault() noexcept {
  const bool f = cycle_bus_fault_ || stats_.bus_off;
  cycle_bus_fault_ = false;
  return f;
}

void FrameCodec::evaluate(std::int64_t now_ns, std::span<hal::Sample> samples) noexcept {
  for (NodeStatus& n : nodes_) {
    if (!(n.heartbeat_s > 0.0)) {
      n.heartbeat_ok = true;
      continue;
    }
    const bool seen = n.last_heartbeat_ns != kNever;
    const bool in_time =
        seen && (now_ns <= n.last_heartbeat_ns || now_ns - n.last_heartbeat_ns <= n.heartbeat_ns);
    n.heartbeat_ok = in_time && n.state == canopen::NmtState::kOperational;
  }
  for (std::size_t i = 0; i < in_.size() && i < samples.size(); ++i) {
    const InChannel& c = in_[i];
    const InFrame& f = in_frames_[c.frame];
    hal::SampleStatus st = c.value_status;
    const bool node_fault = f.node >= 0 && nodes_[static_cast<std::size_t>(f.node)].fault();
    if (node_fault || f.short_fault) {
      st = hal::SampleStatus::kFault;
    } else if (f.last_rx_ns == kNever ||
               (now_ns > f.last_rx_ns && now_ns - f.last_rx_ns > f.deadline_ns)) {
      st = hal::SampleStatus::kStale;
    }
    samples[i] = {c.value, st};
  }
}

bool FrameCodec::output_node_fault() const noexcept {
  for (const OutFrame& f : out_frames_)
    if (f.node >= 0 && nodes_[static_cast<std::size_t>(f.node)].fault()) return true;
  return false;
}

std::span<std::uint8_t> FrameCodec::payload(OutFrame& f) noexcept {
  return {f.rec.bytes.data() + kDataOffset, f.length};
}

std::span<const std::uint8_t> FrameCodec::output_payload(std::size_t frame) const noexcept {
  if (frame >= out_frames_.size()) return {};
  const OutFrame& f = out_frames_[frame];
  return {f.rec.bytes.data() + kDataOffset, f.length};
}

void FrameCodec::pack(std::span<const double> values, hal::CycleStatus& status) noexcept {
  const auto bump = [](std::uint16_t& n) {
    if (n != std::numeric_limits<std::uint16_t>::max()) ++n;
  };
  for (std::size_t i = 0; i < out_.size() && i < values.size(); ++i) {
    OutChannel& c = out_[i];
    const Conversion& cv = c.conv;
    double v = values[i];
    if (!std::isfinite(v)) {
      bump(status.outputs_rejected);
      v = c.applied;
    } else if (!cv.range.contains(v)) {
      bump(status.outputs_clamped);
      v = cv.range.clamp(v);
    }
    c.applied = v;
    const double raw = cv.scaling.to_raw(v);
    std::uint64_t code = 0;
    if (cv.field.type == FieldType::kIeeeFloat) {
      code = float_code(raw, cv.field);
    } else {
      // A range configured wider than the field: the code clamps too, and that counts.
      const double lo = code_value(cv.raw_min, cv.field);
      const double hi = code_value(cv.raw_max, cv.field);
      if ((raw < lo - 0.5 || raw > hi + 0.5) && cv.range.contains(values[i]))
        bump(status.outputs_clamped);
      code = nearest_code(raw, cv.raw_min, cv.raw_max, cv.field.is_signed());
    }
    insert_code(payload(out_frames_[c.frame]), cv.field, code);
  }
}

std::size_t FrameCodec::collect_due(std::uint64_t cycle, std::span<const TxRecord*> out) noexcept {
  std::size_t n = 0;
  for (const OutFrame& f : out_frames_)
    if (cycle % f.divisor == 0 && n < out.size()) out[n++] = &f.rec;
  const SyncConfig& s = config_.sync;
  if (s.enabled && cycle % s.divisor == 0 && n < out.size()) {
    if (s.counter_overflow != 0) {
      sync_counter_ =
          sync_counter_ >= s.counter_overflow ? 1 : static_cast<std::uint8_t>(sync_counter_ + 1);
      sync_.bytes[kDataOffset] = sync_counter_;
    }
    out[n++] = &sync_;
  }
  if (heartbeat_divisor_ != 0 && cycle % heartbeat_divisor_ == 0 && n < out.size())
    out[n++] = &heartbeat_;
  return n;
}

const NodeStatus* FrameCodec::node(std::uint8_t id) const noexcept {
  for (const NodeStatus& n : nodes_)
    if (n.id == id) return &n;
  return nullptr;
}

std::optional<canopen::EmcyRecord> FrameCodec::last_emcy(std::uint8_t id) const noexcept {
  const NodeStatus* n = node(id);
  return n != nullptr ? n->last_emcy : std::nullopt;
}

}  // namespace nanoloop::drivers::can
