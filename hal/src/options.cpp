#include "nanoloop/hal/options.hpp"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <sstream>

#include "nanoloop/hal/parse.hpp"

namespace nanoloop::hal {

namespace {

std::string quote(const std::string& s) { return "\"" + s + "\""; }

std::string kebab_value(std::string s) {
  for (char& c : s)
    if (c == '_') c = '-';
  return s;
}

std::string number_text(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

}  // namespace

OptionError::OptionError(std::string key, const std::string& problem)
    : std::invalid_argument(key + ": " + problem), key_(std::move(key)) {}

const std::string* Options::find(const std::string& key) const {
  const auto it = values_.find(key);
  return it == values_.end() ? nullptr : &it->second;
}

OptionReader::OptionReader(const Options& options)
    : OptionReader(options, "", std::make_shared<std::set<std::string>>(),
                   std::make_shared<std::set<std::string>>()) {}

OptionReader::OptionReader(const Options& options, std::string prefix,
                           std::shared_ptr<std::set<std::string>> used,
                           std::shared_ptr<std::set<std::string>> asked)
    : options_(&options),
      prefix_(std::move(prefix)),
      used_(std::move(used)),
      asked_(std::move(asked)) {}

std::string OptionReader::full_key(const std::string& key) const { return prefix_ + key; }

OptionReader OptionReader::child(const std::string& name) const {
  asked_->insert(prefix_ + name + ".");
  return OptionReader(*options_, prefix_ + name + ".", used_, asked_);
}

OptionReader OptionReader::element(const std::string& list, std::size_t index) const {
  return OptionReader(*options_, prefix_ + list + "[" + std::to_string(index) + "].", used_,
                      asked_);
}

std::size_t OptionReader::list_size(const std::string& list) const {
  asked_->insert(prefix_ + list + "[");
  std::size_t n = 0;
  for (;; ++n) {
    const std::string p = prefix_ + list + "[" + std::to_string(n) + "]";
    const auto it = options_->values().lower_bound(p);
    if (it == options_->values().end() || it->first.compare(0, p.size(), p) != 0) break;
  }
  return n;
}

bool OptionReader::has(const std::string& key) const {
  asked_->insert(full_key(key));
  return options_->contains(full_key(key));
}

bool OptionReader::has_child(const std::string& name) const {
  const std::string p = prefix_ + name + ".";
  const auto it = options_->values().lower_bound(p);
  return it != options_->values().end() && it->first.compare(0, p.size(), p) == 0;
}

const std::string* OptionReader::raw(const std::string& key) const {
  const std::string k = full_key(key);
  asked_->insert(k);
  const std::string* v = options_->find(k);
  if (v != nullptr) used_->insert(k);
  return v;
}

double OptionReader::number(const std::string& key, double fallback) const {
  const std::string* v = raw(key);
  if (v == nullptr) return fallback;
  const std::optional<double> x = parse_finite(*v);
  if (!x) throw OptionError(full_key(key), quote(*v) + " is not a finite number");
  return *x;
}

double OptionReader::positive(const std::string& key, double fallback) const {
  const double x = number(key, fallback);
  if (!(x > 0.0)) throw OptionError(full_key(key), number_text(x) + " is not allowed (> 0)");
  return x;
}

double OptionReader::non_negative(const std::string& key, double fallback) const {
  const double x = number(key, fallback);
  if (!(x >= 0.0)) throw OptionError(full_key(key), number_text(x) + " is not allowed (>= 0)");
  return x;
}

double OptionReader::in_range(const std::string& key, double fallback, double lo, double hi) const {
  const double x = number(key, fallback);
  if (!(x >= lo && x <= hi))
    throw OptionError(full_key(key), number_text(x) + " is not allowed (" + number_text(lo) +
                                         " .. " + number_text(hi) + ")");
  return x;
}

std::int64_t OptionReader::integer(const std::string& key, std::int64_t fallback, std::int64_t lo,
                                   std::int64_t hi) const {
  const std::string* v = raw(key);
  if (v == nullptr) return fallback;
  std::int64_t x = 0;
  const auto [ptr, ec] = std::from_chars(v->data(), v->data() + v->size(), x);
  if (ec != std::errc() || ptr != v->data() + v->size())
    throw OptionError(full_key(key), quote(*v) + " is not an integer");
  if (x < lo || x > hi)
    throw OptionError(full_key(key), std::to_string(x) + " is not allowed (" + std::to_string(lo) +
                                         " .. " + std::to_string(hi) + ")");
  return x;
}

std::uint64_t OptionReader::unsigned_integer(const std::string& key, std::uint64_t fallback) const {
  const std::string* v = raw(key);
  if (v == nullptr) return fallback;
  std::uint64_t x = 0;
  const auto [ptr, ec] = std::from_chars(v->data(), v->data() + v->size(), x);
  if (ec != std::errc() || ptr != v->data() + v->size())
    throw OptionError(full_key(key), quote(*v) + " is not an unsigned integer");
  return x;
}

bool OptionReader::boolean(const std::string& key, bool fallback) const {
  const std::string* v = raw(key);
  if (v == nullptr) return fallback;
  if (const std::optional<bool> b = parse_bool(*v)) return *b;
  throw OptionError(full_key(key), quote(*v) + " is not a boolean (true or false)");
}

std::string OptionReader::string(const std::string& key, const std::string& fallback) const {
  const std::string* v = raw(key);
  return v == nullptr ? fallback : *v;
}

std::string OptionReader::required_string(const std::string& key) const {
  const std::string* v = raw(key);
  if (v == nullptr) throw OptionError(full_key(key), "missing (required)");
  return *v;
}

std::string OptionReader::choice(const std::string& key, const std::string& fallback,
                                 const std::vector<std::string>& allowed) const {
  const std::string v = string(key, fallback);
  for (const std::string& a : allowed) {
    if (a == v) return v;
  }
  const std::string list = fmt::format("{}", fmt::join(allowed, ", "));
  for (const std::string& a : allowed) {
    if (v.find('_') != std::string::npos && a == kebab_value(v))
      throw OptionError(full_key(key), quote(v) + " is not allowed (it was renamed " + quote(a) +
                                           "; one of: " + list + ")");
  }
  throw OptionError(full_key(key), quote(v) + " is not allowed (one of: " + list + ")");
}

namespace {

// "plants[0].sensor.noise_density" -> ("plants[0].sensor.", "noise_density").
std::pair<std::string, std::string> split_leaf(const std::string& key) {
  const std::size_t dot = key.rfind('.');
  const std::size_t cut = dot == std::string::npos ? 0 : dot + 1;
  return {key.substr(0, cut), key.substr(cut)};
}

std::string kebab(std::string s) {
  for (char& c : s)
    if (c == '_') c = '-';
  return s;
}

}  // namespace

void OptionReader::finish(const std::map<std::string, std::string>& renamed) const {
  for (const auto& [k, v] : options_->values()) {
    if (k.compare(0, prefix_.size(), prefix_) != 0) continue;
    if (used_->count(k) != 0) continue;
    const auto [parent, leaf] = split_leaf(k);
    // What is read at the unknown key's level: its siblings, by their first name component.
    std::set<std::string> here;
    for (const std::string& a : *asked_) {
      if (a.size() <= parent.size() || a.compare(0, parent.size(), parent) != 0) continue;
      const std::string rest = a.substr(parent.size());
      const std::size_t end = rest.find_first_of(".[");
      if (end != 0) here.insert(end == std::string::npos ? rest : rest.substr(0, end));
    }
    const auto old = renamed.find(leaf);
    if (old != renamed.end() && here.count(old->second) != 0)
      throw OptionError(
          k, quote(leaf) + " is not allowed (it was renamed " + quote(old->second) + ")");
    if (leaf.find('_') != std::string::npos && here.count(kebab(leaf)) != 0)
      throw OptionError(k, quote(leaf) + " is not allowed (it was renamed " + quote(kebab(leaf)) +
                               ": keys are kebab-case like the rest of the configuration)");
    const std::string list = fmt::format("{}", fmt::join(here, ", "));
    throw OptionError(k, "unknown option " + quote(leaf) +
                             (list.empty() ? std::string(" (no options are read here)")
                                           : " (allowed here: " + list + ")"));
  }
}

}  // namespace nanoloop::hal
