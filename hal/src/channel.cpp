#include "nanoloop/hal/channel.hpp"

#include "nanoloop/hal/backend.hpp"

namespace nanoloop::hal {

std::string_view to_string(Direction d) noexcept {
  switch (d) {
    case Direction::input:
      return "input";
    case Direction::output:
      return "output";
  }
  return "?";
}

std::string_view to_string(SampleStatus s) noexcept {
  switch (s) {
    case SampleStatus::ok:
      return "ok";
    case SampleStatus::stale:
      return "stale";
    case SampleStatus::out_of_range:
      return "out_of_range";
    case SampleStatus::fault:
      return "fault";
  }
  return "?";
}

std::string_view to_string(BackendError e) noexcept {
  switch (e) {
    case BackendError::none:
      return "none";
    case BackendError::not_open:
      return "not_open";
    case BackendError::size_mismatch:
      return "size_mismatch";
    case BackendError::io_error:
      return "io_error";
  }
  return "?";
}

std::optional<std::size_t> find_channel(std::span<const ChannelInfo> channels,
                                        std::string_view name) noexcept {
  for (std::size_t i = 0; i < channels.size(); ++i) {
    if (channels[i].name == name) return i;
  }
  return std::nullopt;
}

}  // namespace nanoloop::hal
