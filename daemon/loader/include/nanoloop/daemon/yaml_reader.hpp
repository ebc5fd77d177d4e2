#pragma once
// Strict reading of YAML configuration: every value is looked up through a YamlNode that knows
// its file, line and key path, so an error says where and what:
//   config/fsm.yaml:14: axes[0].controller.alpha: 0.8 is not allowed (> 1)
// Maps must be closed with finish(), which rejects keys nobody asked for (typos).
//
// Bounded: a configuration comes from an operator's file or over DDS (`select`), and reading it
// must not be a way to exhaust the daemon's memory or stack. Before anything is read, the text
// and its tree are checked against YamlLimits: the size, one document, the number of nodes with
// every alias expanded (yaml-cpp shares an aliased subtree, but whoever walks it visits it once
// per alias: a "billion laughs" file of a few hundred bytes is 10^9 nodes), nesting depth, key
// and scalar lengths, keys that are plain scalars, and no key twice in one map (YAML forbids it;
// yaml-cpp would keep the first and ignore the second silently).

#include <yaml-cpp/yaml.h>

#include <cstddef>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace nanoloop::daemon {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// What a configuration text may be (README "Configuration"). Far above any real setup: the
/// shipped configs have ~150 nodes, 4 levels below the root, keys of at most 24 characters.
struct YamlLimits {
  static constexpr std::size_t kMaxBytes = std::size_t{1} << 20;  ///< 1 MiB
  static constexpr std::size_t kMaxNodes = 100000;                ///< aliases expanded
  static constexpr int kMaxDepth = 32;                            ///< maps and lists nested
  static constexpr std::size_t kMaxKeyLength = 64;
  static constexpr std::size_t kMaxScalarLength = 4096;  ///< a path fits (PATH_MAX)
};

class YamlNode {
 public:
  YamlNode(std::string file, YAML::Node node, std::string path);
  /// Reads and parses a file: a regular file (not a FIFO, a directory or a device: checked
  /// without blocking) of at most YamlLimits::kMaxBytes, holding one YAML document within the
  /// limits. Every problem, yaml-cpp's syntax errors included, is a ConfigError "file:line: ...".
  [[nodiscard]] static YamlNode load_file(const std::string& file);
  /// The same for a text; `name` stands for the file in messages.
  [[nodiscard]] static YamlNode load_string(const std::string& text, const std::string& name);

  // --- maps ---------------------------------------------------------------------------------
  [[nodiscard]] YamlNode required(const std::string& key) const;
  [[nodiscard]] std::optional<YamlNode> optional(const std::string& key) const;
  [[nodiscard]] bool has(const std::string& key) const;
  /// Rejects keys of this map that were not asked for, listing the ones that are allowed.
  void finish() const;

  // --- scalars ------------------------------------------------------------------------------
  [[nodiscard]] double number() const;    ///< finite
  [[nodiscard]] double positive() const;  ///< finite, > 0
  [[nodiscard]] double non_negative() const;
  [[nodiscard]] double in_range(double lo, double hi) const;  ///< finite, lo <= v <= hi
  [[nodiscard]] long integer(long lo, long hi) const;
  [[nodiscard]] bool boolean() const;
  [[nodiscard]] std::string string() const;
  [[nodiscard]] std::string choice(const std::vector<std::string>& allowed) const;
  /// [lo, hi] with lo < hi.
  [[nodiscard]] std::pair<double, double> interval() const;
  /// The same with |lo|, |hi| <= max_abs.
  [[nodiscard]] std::pair<double, double> interval(double max_abs) const;

  // --- sequences ----------------------------------------------------------------------------
  [[nodiscard]] std::vector<YamlNode> sequence() const;
  [[nodiscard]] bool is_map() const { return node_.IsMap(); }

  [[nodiscard]] const std::string& path() const noexcept { return path_; }
  /// The underlying node, for subtrees handed on unread (backend options).
  [[nodiscard]] const YAML::Node& raw() const noexcept { return node_; }
  [[nodiscard]] const std::string& file() const noexcept { return file_; }
  [[nodiscard]] int line() const noexcept;
  /// "file:line: path: problem"
  [[noreturn]] void fail(const std::string& problem) const;
  [[nodiscard]] std::string where() const;

 private:
  void expect_map() const;
  [[nodiscard]] std::string text() const;  // the scalar as written, for messages
  std::string file_;
  YAML::Node node_;
  std::string path_;
  std::shared_ptr<std::set<std::string>> asked_ = std::make_shared<std::set<std::string>>();
};

}  // namespace nanoloop::daemon
