// Links the RT path (daemon/core, daemon/rt) with nothing else: see daemon/CMakeLists.txt. It
// also runs one cycle of a loop without axes on a backend without channels, so the check is a
// program that works, not only one that links.
#include <cstdio>

#include "nanoloop/daemon/loop_core.hpp"
#include "nanoloop/daemon/rt_loop.hpp"

namespace {

class NoBackend final : public nanoloop::hal::Backend {
 public:
  [[nodiscard]] std::string_view kind() const noexcept override { return "none"; }
  [[nodiscard]] std::span<const nanoloop::hal::ChannelInfo> inputs() const noexcept override {
    return {};
  }
  [[nodiscard]] std::span<const nanoloop::hal::ChannelInfo> outputs() const noexcept override {
    return {};
  }
  [[nodiscard]] double sample_period_s() const noexcept override { return 1e-3; }
  void open() override { open_ = true; }
  void close() noexcept override { open_ = false; }
  [[nodiscard]] bool is_open() const noexcept override { return open_; }
  [[nodiscard]] nanoloop::hal::CycleStatus read_inputs(
      std::span<nanoloop::hal::Sample>) noexcept override {
    return {};
  }
  [[nodiscard]] nanoloop::hal::CycleStatus write_outputs(
      std::span<const double>) noexcept override {
    return {};
  }

 private:
  bool open_ = false;
};

}  // namespace

int main() {
  NoBackend backend;
  nanoloop::daemon::LoopSetup setup;
  setup.source = "rt_path_check";
  setup.rate_hz = 1000.0;
  nanoloop::daemon::LoopCore core(setup, backend);
  core.step();
  std::printf("RT path alone: loop core of %zu axes ran one cycle\n", core.axis_count());
  return 0;
}
