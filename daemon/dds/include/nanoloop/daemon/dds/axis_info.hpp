#pragma once
// The AxisInfo topic (nanoloop.idl) to and from a ControllerInfo (controller_info.hpp): the
// daemon writes what an axis runs, clients read it back whole.

#include <memory>
#include <string>
#include <vector>

#include "nanoloop.h"
#include "nanoloop/daemon/controller_info.hpp"

namespace nanoloop::daemon::dds {

/// An AxisInfo sample and the buffers its sequences point into (not copyable: msg points into
/// the vectors).
struct AxisInfoMessage {
  nanoloop_msg_AxisInfo msg{};
  std::vector<nanoloop_msg_InfoParam> params;
  std::vector<nanoloop_msg_InfoFilter> filters;
  std::vector<double> a, b, c, num, den;

  AxisInfoMessage() = default;
  AxisInfoMessage(const AxisInfoMessage&) = delete;
  AxisInfoMessage& operator=(const AxisInfoMessage&) = delete;
};

/// Throws std::length_error when info exceeds a bound of the IDL (parameters, filters, plant
/// degree; names are cut to their bound).
[[nodiscard]] std::unique_ptr<AxisInfoMessage> make_axis_info(const std::string& daemon,
                                                              const std::string& axis,
                                                              std::uint64_t revision,
                                                              const ControllerInfo& info);

/// A received sample back as ControllerInfo. Throws std::invalid_argument for a sample whose
/// sizes do not agree (order vs the A, B, C lengths, order above kMaxRuntimeOrder).
[[nodiscard]] ControllerInfo from_axis_info(const nanoloop_msg_AxisInfo& m);

}  // namespace nanoloop::daemon::dds
