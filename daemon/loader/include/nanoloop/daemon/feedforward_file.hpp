#pragma once
// A learned feedforward table on disk (README "Learning feedforward"): what `nanoloop simulate
// --learn --save` writes and `--load` reads, and what nanoloopd keeps in its --feedforward-dir.
// JSON, versioned:
//   {"format": "nanoloop-feedforward", "version": 1, "axis": "x", "rate_hz": 30000,
//    "trajectory": {"kind": "triangle", "amplitude": 1e-5, "freq_hz": 35.0058}, "spec": "...",
//    "period_samples": 857, "config": "piezo-pi2d", "table": [...]}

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
};

void write_feedforward_file(const FeedforwardFile& f, const std::string& path);
/// Reads and checks the file; throws std::invalid_argument naming the path, the key and what is
/// allowed.
[[nodiscard]] FeedforwardFile read_feedforward_file(const std::string& path);

/// Throws std::invalid_argument (prefixed with `source`) unless f was made for this axis, loop
/// rate and trajectory (as run: its frequency on a whole period of n samples), naming the
/// mismatch.
void check_feedforward_file(const FeedforwardFile& f, const std::string& source,
                            const std::string& axis, double rate_hz, const Trajectory& trajectory,
                            std::size_t n);

}  // namespace nanoloop::daemon
