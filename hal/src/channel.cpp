#include "nanoloop/hal/channel.hpp"

#include "nanoloop/hal/backend.hpp"

namespace nanoloop::hal {

std::string_view to_string(Direction d) noexcept {
  switch (d) {
    case Direction::kInput:
      return "input";
    case Direction::kOutput:
      return "output";
  }
  return "?";
}

std::string_view to_string(SampleStatus s) noexcept {
  switch (s) {
    case SampleStatus::kOk:
      return "ok";
    case SampleStatus::kStale:
      return "stale";
    case SampleStatus::kOutOfRange:
      return "out_of_range";
    case SampleStatus::kFault:
      return "fault";
  }
  return "?";
}

std::string_view to_string(BackendError e) noexcept {
  switch (e) {
    case BackendError::kNone:
      return "none";
    case BackendError::kNotOpen:
      return "not_open";
    case BackendError::kSizeMismatch:
      return "size_mismatch";
    case BackendError::kIoError:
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
