#include "nanoloop/daemon/dds/protocol.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon::dds {

using hal::trim;

std::string sanitize(std::string_view text, std::size_t max) {
  const std::string_view in = text.substr(0, std::min(text.size(), max));
  std::string out;
  out.reserve(in.size() + 16);
  const auto hex = [&](unsigned char c) { out += fmt::format("\\x{:02x}", c); };
  for (std::size_t i = 0; i < in.size();) {
    const auto c = static_cast<unsigned char>(in[i]);
    if (c < 0x80) {
      if (c == '\n')
        out += "\\n";
      else if (c == '\t')
        out += "\\t";
      else if (c == '\r')
        out += "\\r";
      else if (c == 0x1b)
        out += "\\e";
      else if (c < 0x20 || c == 0x7f)
        hex(c);
      else
        out += static_cast<char>(c);
      ++i;
      continue;
    }
    // A UTF-8 sequence: kept when well formed (shortest form, no surrogates, <= U+10FFFF) and
    // not a C1 control (U+0080..U+009F: 8-bit CSI and friends); each byte escaped otherwise.
    const std::size_t len = c >= 0xf0 ? 4 : c >= 0xe0 ? 3 : c >= 0xc0 ? 2 : 0;
    bool ok = len >= 2 && c <= 0xf4 && i + len <= in.size();
    std::uint32_t cp = ok ? (c & (0x7fu >> len)) : 0;
    for (std::size_t k = 1; ok && k < len; ++k) {
      const auto d = static_cast<unsigned char>(in[i + k]);
      ok = (d & 0xc0) == 0x80;
      cp = (cp << 6) | (d & 0x3fu);
    }
    static constexpr std::uint32_t kMin[] = {0, 0, 0x80, 0x800, 0x10000};
    ok = ok && cp >= kMin[len] && cp <= 0x10ffff && !(cp >= 0xd800 && cp <= 0xdfff) &&
         !(cp >= 0x80 && cp <= 0x9f);
    if (ok) {
      out.append(in.substr(i, len));
      i += len;
    } else {
      hex(c);
      ++i;
    }
  }
  if (text.size() > max) out += fmt::format("... ({} bytes)", text.size());
  return out;
}

void put(char* dst, std::size_t capacity, std::string_view s, std::string_view what) {
  if (s.size() + 1 > capacity)
    throw std::length_error(
        fmt::format("{}: {} bytes is too long (at most {})", what, s.size(), capacity - 1));
  std::memcpy(dst, s.data(), s.size());
  dst[s.size()] = '\0';
}

void put_cut(char* dst, std::size_t capacity, std::string_view s) noexcept {
  if (capacity == 0) return;
  const std::size_t n = std::min(s.size(), capacity - 1);
  std::memcpy(dst, s.data(), n);
  dst[n] = '\0';
}

const char* to_string(ReplyCode c) noexcept {
  switch (c) {
    case ReplyCode::kOk:
      return "ok";
    case ReplyCode::kNotFinite:
      return "not-finite";
    case ReplyCode::kOutOfRange:
      return "out-of-range";
    case ReplyCode::kUnknownAxis:
      return "unknown-axis";
    case ReplyCode::kWrongState:
      return "wrong-state";
    case ReplyCode::kMalformed:
      return "malformed";
    case ReplyCode::kBadTune:
      return "bad-tune";
    case ReplyCode::kBusy:
      return "busy";
    case ReplyCode::kStopping:
      return "stopping";
    case ReplyCode::kUnstable:
      return "unstable";
    case ReplyCode::kLowMargin:
      return "low-margin";
    case ReplyCode::kLeased:
      return "leased";
  }
  return "?";
}

std::string to_string(nanoloop_msg_CommandKind kind) {
  switch (kind) {
    case nanoloop_msg_ARM:
      return "arm";
    case nanoloop_msg_DISARM:
      return "disarm";
    case nanoloop_msg_RESET_FAULT:
      return "reset-fault";
    case nanoloop_msg_TUNE:
      return "tune";
    case nanoloop_msg_SET_LIMITS:
      return "set-limits";
    case nanoloop_msg_STOP_TRAJECTORY:
      return "stop-trajectory";
    case nanoloop_msg_SELECT_CONTROLLER:
      return "select-controller";
    case nanoloop_msg_START_EXCITATION:
      return "start-excitation";
    case nanoloop_msg_STOP_EXCITATION:
      return "stop-excitation";
    case nanoloop_msg_ACQUIRE_LEASE:
      return "acquire-lease";
    case nanoloop_msg_RENEW_LEASE:
      return "renew-lease";
    case nanoloop_msg_RELEASE_LEASE:
      return "release-lease";
    case nanoloop_msg_START_LEARNING:
      return "start-learning";
    case nanoloop_msg_STOP_LEARNING:
      return "stop-learning";
  }
  return fmt::format("kind {}", static_cast<int>(kind));
}

std::optional<nanoloop_msg_CommandKind> parse_command_kind(std::string_view n) noexcept {
  if (n == "arm") return nanoloop_msg_ARM;
  if (n == "disarm") return nanoloop_msg_DISARM;
  if (n == "reset-fault" || n == "reset") return nanoloop_msg_RESET_FAULT;
  if (n == "tune") return nanoloop_msg_TUNE;
  if (n == "set-limits") return nanoloop_msg_SET_LIMITS;
  if (n == "stop-trajectory") return nanoloop_msg_STOP_TRAJECTORY;
  if (n == "select-controller" || n == "select") return nanoloop_msg_SELECT_CONTROLLER;
  if (n == "start-excitation") return nanoloop_msg_START_EXCITATION;
  if (n == "stop-excitation") return nanoloop_msg_STOP_EXCITATION;
  if (n == "acquire-lease") return nanoloop_msg_ACQUIRE_LEASE;
  if (n == "renew-lease") return nanoloop_msg_RENEW_LEASE;
  if (n == "release-lease") return nanoloop_msg_RELEASE_LEASE;
  if (n == "start-learning") return nanoloop_msg_START_LEARNING;
  if (n == "stop-learning") return nanoloop_msg_STOP_LEARNING;
  return std::nullopt;
}

bool accepts_all_axes(nanoloop_msg_CommandKind kind) noexcept {
  return kind == nanoloop_msg_ARM || kind == nanoloop_msg_DISARM ||
         kind == nanoloop_msg_RESET_FAULT || kind == nanoloop_msg_STOP_TRAJECTORY;
}

std::string state_name(nanoloop_msg_AxisState state) {
  switch (state) {
    case nanoloop_msg_DISABLED:
      return "DISABLED";
    case nanoloop_msg_ARMED:
      return "ARMED";
    case nanoloop_msg_RUNNING:
      return "RUNNING";
    case nanoloop_msg_FAULT:
      return "FAULT";
  }
  return fmt::format("state {}", static_cast<int>(state));
}

std::vector<KeyValue> parse_key_values(std::string_view args, std::string_view what) {
  std::vector<KeyValue> out;
  std::size_t i = 0;
  while (i < args.size()) {
    while (i < args.size() && (args[i] == ' ' || args[i] == '\t')) ++i;
    if (i >= args.size()) break;
    std::size_t j = i;
    while (j < args.size() && args[j] != ' ' && args[j] != '\t') ++j;
    const std::string_view token = args.substr(i, j - i);
    i = j;
    const auto eq = token.find('=');
    if (eq == std::string_view::npos || eq == 0 || eq + 1 == token.size())
      throw Rejection(ReplyCode::kMalformed,
                      fmt::format("{}: '{}' is not key=value", what, sanitize(token)));
    KeyValue kv{std::string(token.substr(0, eq)), std::string(token.substr(eq + 1))};
    for (const KeyValue& o : out)
      if (o.key == kv.key)
        throw Rejection(ReplyCode::kMalformed,
                        fmt::format("{}: '{}' is given twice", what, sanitize(kv.key)));
    out.push_back(std::move(kv));
  }
  return out;
}

double parse_number(std::string_view text, std::string_view what) {
  const hal::ParsedNumber v = hal::parse_decimal(hal::trim(text));
  if (v.status == hal::NumberStatus::kMalformed || v.status == hal::NumberStatus::kOutOfRange)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: '{}' is not a number", what, sanitize(text)));
  check_finite(v.value, what);
  return v.value;
}

void check_finite(double value, std::string_view what) {
  if (!std::isfinite(value))
    throw Rejection(ReplyCode::kNotFinite,
                    fmt::format("{}: {} is not a finite number", what, value));
}

LimitsArgs parse_limits_args(std::string_view args, std::string_view what) {
  LimitsArgs l;
  const std::vector<KeyValue> kvs = parse_key_values(args, what);
  if (kvs.empty())
    throw Rejection(
        ReplyCode::kMalformed,
        fmt::format("{}: no limits given (expected \"reference=MIN,MAX slew=V\")", what));
  for (const KeyValue& kv : kvs) {
    if (kv.key == "reference") {
      const auto comma = kv.value.find(',');
      if (comma == std::string::npos)
        throw Rejection(ReplyCode::kMalformed,
                        fmt::format("{}: reference '{}' is not MIN,MAX", what, sanitize(kv.value)));
      const double lo = parse_number(std::string_view(kv.value).substr(0, comma),
                                     fmt::format("{}: reference MIN", what));
      const double hi = parse_number(std::string_view(kv.value).substr(comma + 1),
                                     fmt::format("{}: reference MAX", what));
      if (!(lo < hi))
        throw Rejection(
            ReplyCode::kOutOfRange,
            fmt::format("{}: reference [{}, {}] is empty (MIN < MAX needed)", what, lo, hi));
      l.ref_min = lo;
      l.ref_max = hi;
    } else if (kv.key == "slew") {
      const double s = parse_number(kv.value, fmt::format("{}: slew", what));
      if (!(s > 0.0))
        throw Rejection(ReplyCode::kOutOfRange,
                        fmt::format("{}: slew {} is not allowed (> 0)", what, s));
      l.slew_per_s = s;
    } else {
      throw Rejection(
          ReplyCode::kMalformed,
          fmt::format("{}: unknown key '{}' (allowed: reference, slew)", what, sanitize(kv.key)));
    }
  }
  return l;
}

std::string format_limits_args(const LimitsArgs& l) {
  std::string s;
  if (l.ref_min && l.ref_max) s = fmt::format("reference={},{}", *l.ref_min, *l.ref_max);
  if (l.slew_per_s) s += fmt::format("{}slew={}", s.empty() ? "" : " ", *l.slew_per_s);
  return s;
}

std::vector<std::string> split_axes(std::string_view axes) {
  std::vector<std::string> out;
  std::size_t start = 0;
  for (;;) {
    const auto comma = axes.find(',', start);
    const std::string_view name = trim(axes.substr(
        start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
    if (name.empty())
      throw Rejection(ReplyCode::kMalformed,
                      fmt::format("axes '{}': an axis name is empty", sanitize(axes)));
    for (const std::string& o : out)
      if (o == name)
        throw Rejection(ReplyCode::kMalformed, fmt::format("axes '{}': axis '{}' is given twice",
                                                           sanitize(axes), sanitize(name)));
    out.emplace_back(name);
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (out.size() > 2)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("axes '{}': at most two axes (x,y for a circle)", sanitize(axes)));
  return out;
}

LearningArgs parse_learning_args(std::string_view args, std::string_view what) {
  const std::size_t b = args.find_first_not_of(" \t");
  if (b == std::string_view::npos || args.substr(b).find('=') < args.substr(b).find(':'))
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: no trajectory given (args: SPEC [iterations=N] "
                                "[cutoff-hz=F] [gain=A] [keep=1] [model=...], SPEC triangle:... or "
                                "sine:...)",
                                what));
  const std::size_t e = std::min(args.find_first_of(" \t", b), args.size());
  LearningArgs out;
  out.spec = std::string(args.substr(b, e - b));
  for (const KeyValue& kv : parse_key_values(args.substr(e), what)) {
    const std::string field = fmt::format("{}: {}", what, kv.key);
    if (kv.key == "iterations") {
      const double v = parse_number(kv.value, field);
      if (!(v >= 0 && v <= kMaxLearningIterations) || v != std::floor(v))
        throw Rejection(ReplyCode::kOutOfRange,
                        fmt::format("{} {} is not allowed (a whole number, 0 to {}; 0 plays a "
                                    "kept table)",
                                    field, sanitize(kv.value), kMaxLearningIterations));
      out.iterations = static_cast<int>(v);
    } else if (kv.key == "cutoff-hz") {
      const double v = parse_number(kv.value, field);
      if (!(v > 0))
        throw Rejection(
            ReplyCode::kOutOfRange,
            fmt::format("{} {} is not allowed (> 0, at most half the loop rate)", field, v));
      out.cutoff_hz = v;
    } else if (kv.key == "gain") {
      const double v = parse_number(kv.value, field);
      if (!(v > 0 && v <= 1))
        throw Rejection(ReplyCode::kOutOfRange,
                        fmt::format("{} {} is not allowed (0 < gain <= 1)", field, v));
      out.gain = v;
    } else if (kv.key == "keep") {
      if (kv.value != "0" && kv.value != "1")
        throw Rejection(ReplyCode::kMalformed,
                        fmt::format("{} '{}' is not allowed (1: keep learning for all the "
                                    "iterations, 0: stop when the error stops falling)",
                                    field, sanitize(kv.value)));
      out.keep = kv.value == "1";
    } else if (kv.key == "model" || kv.key == "model2") {
      std::optional<LearningModel>& slot = kv.key == "model" ? out.model : out.model2;
      LearningModel m = parse_learning_model(kv.value, field);
      if (slot) m.source = slot->source;
      slot = std::move(m);
    } else if (kv.key == "model-source" || kv.key == "model2-source") {
      std::optional<LearningModel>& slot = kv.key == "model-source" ? out.model : out.model2;
      if (kv.value.size() > 200)
        throw Rejection(
            ReplyCode::kOutOfRange,
            fmt::format("{} is {} characters long (at most 200)", field, kv.value.size()));
      if (!slot) slot.emplace();
      slot->source = sanitize(kv.value, 200);
    } else if (kv.key == "with") {
      if (kv.value.empty() || kv.value.size() > 64)
        throw Rejection(ReplyCode::kMalformed,
                        fmt::format("{} '{}' is not allowed (an axis name, 1 to 64 characters)",
                                    field, sanitize(kv.value, 64)));
      out.with = sanitize(kv.value, 64);
    } else {
      throw Rejection(ReplyCode::kMalformed,
                      fmt::format("{}: unknown key '{}' after the spec (allowed: iterations, "
                                  "cutoff-hz, gain, keep, model, model-source, with, model2, "
                                  "model2-source)",
                                  what, sanitize(kv.key)));
    }
  }
  if (out.model && out.model->den.empty())
    throw Rejection(
        ReplyCode::kMalformed,
        fmt::format("{}: model-source given without model=num:...;den:...;delay:...", what));
  if (out.model2 && out.model2->den.empty())
    throw Rejection(
        ReplyCode::kMalformed,
        fmt::format("{}: model2-source given without model2=num:...;den:...;delay:...", what));
  if (out.model2 && out.with.empty())
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: model2 is the second axis's model: it needs with=AXIS (a "
                                "circle's second axis)",
                                what));
  return out;
}

LearningModel parse_learning_model(std::string_view text, std::string_view what) {
  const auto grammar = "(model=num:B0,B1,...;den:A0,A1,...;delay:T, ascending powers of s)";
  LearningModel m;
  bool num = false, den = false, delay = false;
  std::size_t i = 0;
  while (i <= text.size()) {
    const std::size_t j = std::min(text.find(';', i), text.size());
    const std::string_view part = text.substr(i, j - i);
    i = j + 1;
    const std::size_t colon = part.find(':');
    const std::string_view name = part.substr(0, colon);
    if (colon == std::string_view::npos || (name != "num" && name != "den" && name != "delay"))
      throw Rejection(ReplyCode::kMalformed, fmt::format("{}: '{}' is not num:..., den:... or "
                                                         "delay:... {}",
                                                         what, sanitize(part, 64), grammar));
    bool& seen = name == "num" ? num : name == "den" ? den : delay;
    if (seen)
      throw Rejection(ReplyCode::kMalformed,
                      fmt::format("{}: {} is given twice {}", what, name, grammar));
    seen = true;
    const std::string_view values = part.substr(colon + 1);
    const std::string where = fmt::format("{} {}", what, name);
    if (name == "delay") {
      m.delay_s = parse_number(values, where);
      if (!(m.delay_s >= 0.0 && m.delay_s <= kMaxModelDelay))
        throw Rejection(ReplyCode::kOutOfRange, fmt::format("{} {} s is not allowed (0 to {} s)",
                                                            where, m.delay_s, kMaxModelDelay));
      continue;
    }
    std::vector<double>& c = name == "num" ? m.num : m.den;
    std::size_t k = 0;
    while (k <= values.size()) {
      const std::size_t e = std::min(values.find(',', k), values.size());
      if (c.size() == kMaxModelCoefficients)
        throw Rejection(ReplyCode::kOutOfRange,
                        fmt::format("{}: more than {} coefficients", where, kMaxModelCoefficients));
      c.push_back(parse_number(values.substr(k, e - k), fmt::format("{}[{}]", where, c.size())));
      k = e + 1;
    }
  }
  if (!num || !den)
    throw Rejection(ReplyCode::kMalformed,
                    fmt::format("{}: {} missing {}", what, !num ? "num" : "den", grammar));
  while (m.den.size() > 1 && m.den.back() == 0.0) m.den.pop_back();
  while (m.num.size() > 1 && m.num.back() == 0.0) m.num.pop_back();
  if (m.den.back() == 0.0)
    throw Rejection(ReplyCode::kOutOfRange, fmt::format("{}: den is zero", what));
  if (m.num.size() > m.den.size())
    throw Rejection(ReplyCode::kOutOfRange,
                    fmt::format("{}: num has degree {} above den's {} (a plant is proper)", what,
                                m.num.size() - 1, m.den.size() - 1));
  return m;
}

std::string format_learning_model(const LearningModel& m) {
  return fmt::format("num:{:.17g};den:{:.17g};delay:{:.17g}", fmt::join(m.num, ","),
                     fmt::join(m.den, ","), m.delay_s);
}

std::string format_learning_args(const LearningArgs& a) {
  std::string s = a.spec + fmt::format(" iterations={}", a.iterations);
  if (a.cutoff_hz) s += fmt::format(" cutoff-hz={}", *a.cutoff_hz);
  if (a.gain) s += fmt::format(" gain={}", *a.gain);
  if (a.keep) s += " keep=1";
  const auto model = [&](const std::optional<LearningModel>& m, const char* key) {
    if (!m) return;
    s += fmt::format(" {}={}", key, format_learning_model(*m));
    if (!m->source.empty()) {
      std::string src = m->source;  // one token: no spaces
      for (char& ch : src)
        if (ch == ' ' || ch == '\t') ch = '_';
      s += fmt::format(" {}-source={}", key, src);
    }
  };
  model(a.model, "model");
  if (!a.with.empty()) s += " with=" + a.with;
  model(a.model2, "model2");
  return s;
}

}  // namespace nanoloop::daemon::dds
