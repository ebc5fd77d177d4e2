#pragma once
// A learned feedforward table on disk (README "Learning feedforward"): what `nanoloop simulate
// --learn --save` writes and `--load` reads, and what nanoloopd keeps in its --feedforward-dir.
// JSON, versioned:
//   {"format": "nanoloop-feedforward", "version": 1, "axis": "x", "rate_hz": 30000,
//    "trajectory": {"kind": "triangle", "amplitude": 1e-5, "freq_hz": 35.0058}, "spec": "...",
//    "period_samples": 857, "config": "piezo-pi2d", "table": [...]}
// A circle's table is one axis's: "component": 1 for the axis that runs its y (absent: 0, x).

#include <cstddef>
#include <string>
#include <vector>

#include "nanoloop/daemon/trajectory.hpp"

namespace nanoloop::daemon {

struct FeedforwardFile {
  std::string axis;
  double rate_hz = 0.0;
  TrajectoryKind kind = TrajectoryKind::kTriangle;
  double amplitude = 0.0;
  double freq_hz = 0.0;
  std::string spec;
  std::string config;
  std::vector<double> table;
  std::size_t component =
      0;  ///< which of the trajectory's axes the table is for (circle: 0 x, 1 y)
};

void write_feedforward_file(const FeedforwardFile& f, const std::string& path);
/// Reads and checks the file; throws std::invalid_argument naming the path, the key and what is
/// allowed.
[[nodiscard]] FeedforwardFile read_feedforward_file(const std::string& path);

/// Throws std::invalid_argument (prefixed with `source`) unless f was made for this axis, loop
/// rate, trajectory (as run: its frequency on a whole period of n samples) and component of it
/// (a circle's x or y), naming the mismatch.
void check_feedforward_file(const FeedforwardFile& f, const std::string& source,
                            const std::string& axis, double rate_hz, const Trajectory& trajectory,
                            std::size_t n, std::size_t component = 0);

}  // namespace nanoloop::daemon
