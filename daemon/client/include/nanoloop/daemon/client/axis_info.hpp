#pragma once
// The client's side of the AxisInfo topic (what each axis runs; nanoloop.idl): `nanoloop info`,
// `nanoloop record --h5` (the coefficients as attributes) and `nanoloop serve` (its controller
// endpoint) read it here.

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>

#include "nanoloop/daemon/client/session.hpp"
#include "nanoloop/daemon/controller_info.hpp"
#include "nanoloop/daemon/dds/dds.hpp"

namespace nanoloop::daemon::client {

/// The newest AxisInfo of every (daemon, axis) seen on a participant. Transient-local: a new
/// cache gets each axis's current info as soon as the daemon is discovered. One thread at a time.
class AxisInfoCache {
 public:
  struct Entry {
    std::uint64_t revision = 0;
    ControllerInfo info;
  };
  using Key = std::pair<std::string, std::string>;  ///< daemon, axis

  explicit AxisInfoCache(const dds::Participant& p);

  /// Takes what arrived (non-blocking); true when some entry changed. A sample that does not
  /// decode (from_axis_info) is dropped and its message kept in last_error().
  bool poll();
  /// Polls until (daemon, axis) is seen with a revision >= min_revision, or until `until`.
  [[nodiscard]] const Entry* wait(const std::string& daemon, const std::string& axis,
                                  Clock::time_point until, std::uint64_t min_revision = 0);
  [[nodiscard]] const Entry* find(const std::string& daemon, const std::string& axis) const;
  [[nodiscard]] const std::map<Key, Entry>& entries() const noexcept { return entries_; }
  [[nodiscard]] const std::string& last_error() const noexcept { return last_error_; }

 private:
  dds::Reader<nanoloop_msg_AxisInfo> reader_;
  std::map<Key, Entry> entries_;
  std::string last_error_;
};

/// `nanoloop info --json`: {daemon, axis, revision, ...to_json(info)}.
[[nodiscard]] nlohmann::json info_json(const std::string& daemon, const std::string& axis,
                                       const AxisInfoCache::Entry& e);
/// The same as text for a person: parameters with units, limits, filters, plant, coefficients.
[[nodiscard]] std::string info_text(const std::string& daemon, const std::string& axis,
                                    const AxisInfoCache::Entry& e);

}  // namespace nanoloop::daemon::client
