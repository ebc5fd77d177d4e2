#include "nanoloop/hal/registry.hpp"

#include <fmt/format.h>

#include <cmath>
#include <ranges>
#include <stdexcept>

namespace nanoloop::hal {

void BackendRegistry::add(const std::string& name, BackendFactory factory) {
  if (name.empty()) throw std::invalid_argument("backend registry: empty backend name");
  if (!factory) throw std::invalid_argument("backend registry: no factory for \"" + name + "\"");
  if (contains(name))
    throw std::invalid_argument("backend registry: \"" + name + "\" is already registered");
  entries_.push_back({name, std::move(factory)});
}

bool BackendRegistry::contains(std::string_view name) const noexcept {
  for (const Entry& e : entries_) {
    if (e.name == name) return true;
  }
  return false;
}

std::vector<std::string> BackendRegistry::names() const {
  std::vector<std::string> n;
  for (const Entry& e : entries_) n.push_back(e.name);
  return n;
}

std::unique_ptr<Backend> BackendRegistry::create(std::string_view name, const Options& options,
                                                 const BackendContext& context) const {
  if (!(context.sample_period_s > 0.0) || !std::isfinite(context.sample_period_s))
    throw std::invalid_argument("backend \"" + std::string(name) +
                                "\": the sample period must be finite and > 0 (got " +
                                std::to_string(context.sample_period_s) + " s)");
  for (const Entry& e : entries_) {
    if (e.name == name) return e.factory(options, context);
  }
  const std::string known =
      fmt::format("{}", fmt::join(entries_ | std::views::transform(&Entry::name), ", "));
  throw std::invalid_argument("unknown backend \"" + std::string(name) + "\" (known: " + known +
                              ")");
}

}  // namespace nanoloop::hal
