#pragma once
// Backend options as flat key/value text, the one form every backend (and every config format)
// can share. A tree is written with the path notation the YAML reader uses in its messages:
//
//   seed                 = 42
//   plants[0].kind       = piezo-xy
//   plants[0].tau-fix-s  = 90e-6
//   plants[0].modes[1].sigma2 = 10000
//   faults[0].channel    = stage.x.position
//
// A config loader can flatten any YAML map under `backend.options` into this form without
// knowing the backend (maps -> "a.b", sequences -> "a[0]", scalars as written) and keep a
// key -> file:line table: every error here is an OptionError that carries the key, so the
// loader can say where it is. Values are parsed locale-independently (std::from_chars).
//
// Keys and word values are kebab-case like the rest of a configuration file ("noise-density",
// "piezo-xy"); an old snake_case spelling is refused with the new one named.
//
// Design-time only: allocates, throws.

#include <cstdint>
#include <initializer_list>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace nanoloop::hal {

/// A bad or unknown option. what() is "<key>: <problem>"; key() is the bare key.
class OptionError : public std::invalid_argument {
 public:
  OptionError(std::string key, const std::string& problem);
  [[nodiscard]] const std::string& key() const noexcept { return key_; }

 private:
  std::string key_;
};

class Options {
 public:
  Options() = default;
  Options(std::initializer_list<std::pair<const std::string, std::string>> kv) : values_(kv) {}

  void set(const std::string& key, std::string value) { values_[key] = std::move(value); }
  [[nodiscard]] bool contains(const std::string& key) const { return values_.count(key) != 0; }
  [[nodiscard]] const std::string* find(const std::string& key) const;
  [[nodiscard]] const std::map<std::string, std::string>& values() const noexcept {
    return values_;
  }
  [[nodiscard]] bool empty() const noexcept { return values_.empty(); }

 private:
  std::map<std::string, std::string> values_;
};

/// Reads typed values out of Options and remembers which keys were asked for, so finish() can
/// reject the rest (typos). A reader can be scoped to a prefix: `r.child("plants[0]")` reads
/// "plants[0].kind" as "kind"; all children share the record of used keys.
class OptionReader {
 public:
  explicit OptionReader(const Options& options);

  [[nodiscard]] OptionReader child(const std::string& name) const;
  [[nodiscard]] OptionReader element(const std::string& list, std::size_t index) const;
  /// Number of elements list[0], list[1], ... present (the first gap ends the list).
  [[nodiscard]] std::size_t list_size(const std::string& list) const;
  [[nodiscard]] bool has(const std::string& key) const;
  /// True when any key starts with this child's prefix (e.g. "hysteresis.").
  [[nodiscard]] bool has_child(const std::string& name) const;

  [[nodiscard]] double number(const std::string& key, double fallback) const;  ///< finite
  [[nodiscard]] double positive(const std::string& key, double fallback) const;
  [[nodiscard]] double non_negative(const std::string& key, double fallback) const;
  [[nodiscard]] double in_range(const std::string& key, double fallback, double lo,
                                double hi) const;
  [[nodiscard]] std::int64_t integer(const std::string& key, std::int64_t fallback, std::int64_t lo,
                                     std::int64_t hi) const;
  [[nodiscard]] std::uint64_t unsigned_integer(const std::string& key,
                                               std::uint64_t fallback) const;
  [[nodiscard]] bool boolean(const std::string& key,
                             bool fallback) const;  ///< true or false (parse.hpp)
  [[nodiscard]] std::string string(const std::string& key, const std::string& fallback) const;
  [[nodiscard]] std::string required_string(const std::string& key) const;
  [[nodiscard]] std::string choice(const std::string& key, const std::string& fallback,
                                   const std::vector<std::string>& allowed) const;

  /// Throws OptionError for the first key under this reader's prefix nobody asked for, naming
  /// the keys that are read at its level ("allowed here: a, b, sensor"). A key renamed in an
  /// earlier version gets its new name instead: `renamed` maps old leaf names to new ones
  /// ("K" -> "gain"); a leaf whose '_' read as '-' is a key asked for here needs no entry
  /// ("delay_s" -> "delay-s").
  void finish(const std::map<std::string, std::string>& renamed = {}) const;

  [[nodiscard]] std::string full_key(const std::string& key) const;

 private:
  OptionReader(const Options& options, std::string prefix,
               std::shared_ptr<std::set<std::string>> used,
               std::shared_ptr<std::set<std::string>> asked);
  [[nodiscard]] const std::string* raw(const std::string& key) const;

  const Options* options_;
  std::string prefix_;                            ///< "" or "plants[0]."
  std::shared_ptr<std::set<std::string>> used_;   ///< keys asked for and present
  std::shared_ptr<std::set<std::string>> asked_;  ///< every key asked for, present or not
};

}  // namespace nanoloop::hal
