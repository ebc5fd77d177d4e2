#include "nanoloop/daemon/yaml_reader.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <utility>
#include <vector>

#include "nanoloop/hal/parse.hpp"

namespace nanoloop::daemon {

YamlNode::YamlNode(std::string file, YAML::Node node, std::string path)
    : file_(std::move(file)), node_(std::move(node)), path_(std::move(path)) {}

namespace {

std::string file_kind(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO (named pipe)";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

std::string too_big(const std::string& name, std::size_t bytes) {
  const double mib = static_cast<double>(bytes) / (1024.0 * 1024.0);
  return fmt::format("{}: {} is not allowed (a configuration of at most 1 MiB)", name,
                     mib >= 1.05 ? fmt::format("{:.1f} MiB", mib) : fmt::format("{} bytes", bytes));
}

std::string mark_of(const std::string& name, const YAML::Mark& m) {
  return m.line >= 0 ? fmt::format("{}:{}", name, m.line + 1) : name;
}

// The tree check of yaml_reader.hpp, before anything reads the tree. Visits each node once per
// path to it (aliases expanded), so it stops after kMaxNodes visits whatever the file expands to.
class TreeCheck {
 public:
  explicit TreeCheck(const std::string& name) : name_(name) {}

  void check(const YAML::Node& n, const std::string& path, int depth) {
    if (++nodes_ > YamlLimits::kMaxNodes)
      fail(n, path,
           fmt::format("more than {} nodes, aliases expanded, are not allowed (an alias expanding "
                       "that far is not a configuration)",
                       YamlLimits::kMaxNodes));
    if (depth > YamlLimits::kMaxDepth)
      fail(n, path,
           fmt::format("nesting deeper than {} levels is not allowed", YamlLimits::kMaxDepth));
    if (n.IsScalar()) {
      if (n.Scalar().size() > YamlLimits::kMaxScalarLength)
        fail(n, path,
             fmt::format("a value of {} characters is not allowed (at most {})", n.Scalar().size(),
                         YamlLimits::kMaxScalarLength));
    } else if (n.IsSequence()) {
      for (std::size_t i = 0; i < n.size(); ++i)
        check(n[i], fmt::format("{}[{}]", path, i), depth + 1);
    } else if (n.IsMap()) {
      std::vector<std::pair<std::string, int>> seen;
      for (const auto& kv : n) {
        const YAML::Node& k = kv.first;
        if (!k.IsScalar()) fail(k, path, "a key is a plain name, not a list or a map");
        const std::string& key = k.Scalar();
        const std::string p = path.empty() ? key : path + "." + key;
        if (key.size() > YamlLimits::kMaxKeyLength)
          fail(k, path,
               fmt::format("a key of {} characters is not allowed (at most {})", key.size(),
                           YamlLimits::kMaxKeyLength));
        const int line = k.Mark().line + 1;
        for (const auto& [other, other_line] : seen) {
          if (other == key)
            fail(k, p,
                 fmt::format("'{}' is not allowed twice in one map (also at line {})", key,
                             other_line));
        }
        seen.emplace_back(key, line);
        check(kv.second, p, depth + 1);
      }
    }
  }

 private:
  [[noreturn]] void fail(const YAML::Node& n, const std::string& path,
                         const std::string& problem) const {
    throw ConfigError(fmt::format("{}: {}{}", mark_of(name_, n.Mark()),
                                  path.empty() ? "" : path + ": ", problem));
  }
  const std::string& name_;
  std::size_t nodes_ = 0;
};

}  // namespace

YamlNode YamlNode::load_file(const std::string& file) {
  // O_NONBLOCK: opening a FIFO does not wait for a writer; fstat then says what it is. The type
  // and size come from the open file itself, so nothing can swap the file in between.
  const int fd = ::open(file.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
    throw ConfigError(
        fmt::format("{}: cannot open the configuration file: {}", file, std::strerror(errno)));
  struct stat st {};
  std::string text;
  std::string problem;
  if (::fstat(fd, &st) != 0) {
    problem = fmt::format("{}: cannot stat the configuration file: {}", file, std::strerror(errno));
  } else if (!S_ISREG(st.st_mode)) {
    problem = fmt::format("{}: is {}, not allowed (a configuration is a regular file)", file,
                          file_kind(st.st_mode));
  } else if (static_cast<std::size_t>(st.st_size) > YamlLimits::kMaxBytes) {
    problem = too_big(file, static_cast<std::size_t>(st.st_size));
  } else {
    // Read at most one byte more than allowed: a file that grows after fstat is caught too.
    text.resize(YamlLimits::kMaxBytes + 1);
    std::size_t got = 0;
    while (got < text.size()) {
      const ssize_t n = ::read(fd, text.data() + got, text.size() - got);
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) {
        problem =
            fmt::format("{}: cannot read the configuration file: {}", file, std::strerror(errno));
        break;
      }
      if (n == 0) break;
      got += static_cast<std::size_t>(n);
    }
    text.resize(got);
  }
  ::close(fd);
  if (!problem.empty()) throw ConfigError(problem);
  return load_string(text, file);
}

YamlNode YamlNode::load_string(const std::string& text, const std::string& name) {
  if (text.size() > YamlLimits::kMaxBytes) throw ConfigError(too_big(name, text.size()));
  std::vector<YAML::Node> docs;
  try {
    docs = YAML::LoadAll(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(fmt::format("{}: YAML syntax error: {}", mark_of(name, e.mark), e.msg));
  }
  if (docs.size() > 1)
    throw ConfigError(
        fmt::format("{}: a second YAML document is not allowed (one configuration per text; no "
                    "'---' after the first)",
                    mark_of(name, docs[1].Mark())));
  if (docs.empty()) return YamlNode(name, YAML::Node(), "");
  TreeCheck(name).check(docs[0], "", 0);
  return YamlNode(name, docs[0], "");
}

int YamlNode::line() const noexcept {
  const YAML::Mark m = node_.Mark();
  return m.line >= 0 ? m.line + 1 : 0;
}

std::string YamlNode::where() const {
  return path_.empty() ? fmt::format("{}:{}", file_, line())
                       : fmt::format("{}:{}: {}", file_, line(), path_);
}

void YamlNode::fail(const std::string& problem) const {
  throw ConfigError(where() + ": " + problem);
}

void YamlNode::expect_map() const {
  if (!node_.IsMap())
    fail(node_.IsNull() ? "expected a map of keys, found nothing" : "expected a map of keys");
}

bool YamlNode::has(const std::string& key) const {
  expect_map();
  asked_->insert(key);
  return static_cast<bool>(std::as_const(node_)[key]);
}

namespace {

// Levenshtein distance: how many single-letter edits turn a into b.
std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

}  // namespace

YamlNode YamlNode::required(const std::string& key) const {
  expect_map();
  asked_->insert(key);
  const YAML::Node child = std::as_const(node_)[key];
  const std::string child_path = path_.empty() ? key : path_ + "." + key;
  if (!child) {
    // Most missing keys are typos: name what is here, not asked for yet, and spelled like it
    // (a key merely not read yet, 'delay' when 'modes' is missing, is no hint: left out).
    std::string unknown;
    for (const auto& kv : node_) {
      const std::string k = kv.first.as<std::string>();
      if (asked_->count(k) == 0 &&
          edit_distance(k, key) <= std::max<std::size_t>(2, key.size() / 3))
        unknown += fmt::format("{}'{}' at line {}", unknown.empty() ? "" : ", ", k,
                               kv.first.Mark().line + 1);
    }
    fail(fmt::format("missing required key '{}'{}", key,
                     unknown.empty() ? "" : " (not recognised here: " + unknown + ")"));
  }
  return YamlNode(file_, child, child_path);
}

std::optional<YamlNode> YamlNode::optional(const std::string& key) const {
  expect_map();
  asked_->insert(key);
  const YAML::Node child = std::as_const(node_)[key];
  if (!child) return std::nullopt;
  return YamlNode(file_, child, path_.empty() ? key : path_ + "." + key);
}

void YamlNode::finish() const {
  expect_map();
  for (const auto& kv : node_) {
    const std::string key = kv.first.as<std::string>();
    if (asked_->count(key) == 0) {
      const std::string p = path_.empty() ? key : path_ + "." + key;
      throw ConfigError(fmt::format("{}:{}: {}: unknown key '{}' (allowed here: {})", file_,
                                    kv.first.Mark().line + 1, p, key, fmt::join(*asked_, ", ")));
    }
  }
}

std::string YamlNode::text() const {
  if (node_.IsScalar()) return "'" + node_.Scalar() + "'";
  if (node_.IsSequence()) return "a list";
  if (node_.IsMap()) return "a map";
  return "nothing";
}

double YamlNode::number() const {
  if (!node_.IsScalar()) fail(fmt::format("{} is not a number", text()));
  const hal::ParsedNumber v = hal::parse_decimal(node_.Scalar());
  if (v.status == hal::NumberStatus::kMalformed || v.status == hal::NumberStatus::kOutOfRange)
    fail(fmt::format("{} is not a number", text()));
  if (v.status == hal::NumberStatus::kNotFinite)
    fail(fmt::format("{} is not allowed (a finite number)", text()));
  return v.value;
}

double YamlNode::positive() const {
  const double v = number();
  if (!(v > 0.0)) fail(fmt::format("{} is not allowed (> 0)", text()));
  return v;
}

double YamlNode::non_negative() const {
  const double v = number();
  if (!(v >= 0.0)) fail(fmt::format("{} is not allowed (>= 0)", text()));
  return v;
}

double YamlNode::in_range(double lo, double hi) const {
  const double v = number();
  if (!(v >= lo && v <= hi)) fail(fmt::format("{} is not allowed ({} .. {})", text(), lo, hi));
  return v;
}

long YamlNode::integer(long lo, long hi) const {
  if (!node_.IsScalar()) fail(fmt::format("{} is not an integer", text()));
  const std::string& s = node_.Scalar();
  long v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size())
    fail(fmt::format("{} is not an integer", text()));
  if (v < lo || v > hi) fail(fmt::format("{} is not allowed ({} .. {})", text(), lo, hi));
  return v;
}

bool YamlNode::boolean() const {
  if (node_.IsScalar())
    if (const std::optional<bool> b = hal::parse_bool(node_.Scalar())) return *b;
  fail(fmt::format("{} is not allowed (true or false)", text()));
}

std::string YamlNode::string() const {
  if (!node_.IsScalar()) fail(fmt::format("{} is not allowed (a string)", text()));
  return node_.Scalar();
}

std::string YamlNode::choice(const std::vector<std::string>& allowed) const {
  const std::string s = string();
  for (const std::string& a : allowed)
    if (s == a) return s;
  fail(fmt::format("{} is not allowed (one of: {})", text(), fmt::join(allowed, ", ")));
}

std::pair<double, double> YamlNode::interval() const {
  if (!node_.IsSequence() || node_.size() != 2)
    fail(fmt::format("{} is not allowed ([min, max])", text()));
  const YamlNode lo(file_, node_[0], path_ + "[0]");
  const YamlNode hi(file_, node_[1], path_ + "[1]");
  const double a = lo.number(), b = hi.number();
  if (!(a < b)) fail(fmt::format("[{}, {}] is not allowed (min < max)", a, b));
  return {a, b};
}

std::pair<double, double> YamlNode::interval(double max_abs) const {
  const auto [a, b] = interval();
  if (!(std::abs(a) <= max_abs && std::abs(b) <= max_abs))
    fail(fmt::format("[{}, {}] is not allowed (min < max, both within +-{:g})", a, b, max_abs));
  return {a, b};
}

std::vector<YamlNode> YamlNode::sequence() const {
  if (!node_.IsSequence()) fail(fmt::format("{} is not allowed (a list)", text()));
  std::vector<YamlNode> out;
  for (std::size_t i = 0; i < node_.size(); ++i)
    out.emplace_back(file_, node_[i], fmt::format("{}[{}]", path_, i));
  return out;
}

}  // namespace nanoloop::daemon
