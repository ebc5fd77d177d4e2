#pragma once
// The HDF5 file of `nanoloop record --h5`: the same samples as its CSV, one group per axis, and
// what a lab needs to read them later as attributes (units, the daemon, its rate, the config,
// the controllers, nanoloop's version, the loss counts). Written with the HDF5 C library
// (Debian's libhdf5); only this file's .cpp includes it.
//
// Layout (README "HDF5 recordings"):
//   /                 attributes: daemon, domain, rate_hz, decimate, samples, lost_samples, gaps,
//                     daemon_telemetry_dropped, nanoloop_version, nanoloop_revision, created_by,
//                     config_yaml and config_file (when given), complete
//   /seq              u64 [n]: the sample numbers (a gap is a lost sample)
//   /<axis>/          attributes: sensor, sensor_unit, actuator, actuator_unit, controller;
//                     from the daemon's AxisInfo when it published one (README "nanoloop info"):
//                     controller_order, controller_A [n][n], controller_B [n][2], controller_C
//                     [n], controller_D [2], controller_dt_s (x[k+1] = A x + B [r; y],
//                     u = C x + D [r; y]), controller_revision, controller_info (the whole
//                     AxisInfo as `nanoloop info --json` prints it), and per design parameter
//                     parameter.<key> (f64) with its unit in parameter.<key>.unit
//   /<axis>/t         f64 [n] loop time [s]          /<axis>/due_ns   u64 [n] CLOCK_MONOTONIC [ns]
//   /<axis>/reference, measurement, error  f64 [n] [sensor_unit]
//   /<axis>/output    f64 [n] [actuator_unit]        /<axis>/state    u8 [n] (legend attribute)
// Every dataset is chunked and written chunk by chunk from the record: no second copy of it.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "nanoloop/daemon/client/axis_info.hpp"
#include "nanoloop/daemon/client/session.hpp"
#include "nanoloop/daemon/client/telemetry.hpp"
#include "nanoloop/daemon/controller_info.hpp"

namespace nanoloop::daemon::client {

struct H5Axis {
  std::string name;
  std::string sensor, sensor_unit;
  std::string actuator, actuator_unit;
  std::string controller;              ///< the method the axis ran (Status.axes[].controller)
  std::optional<ControllerInfo> info;  ///< its AxisInfo at the end of the record
  std::uint64_t info_revision = 0;
};

struct H5Metadata {
  std::string daemon;
  std::uint32_t domain = 0;
  double rate_hz = 0.0;        ///< the daemon's configured rate (Status.rate_hz)
  std::uint32_t decimate = 1;  ///< every decimate-th sample of the telemetry is in the file
  std::string created_by = "nanoloop record";
  std::vector<H5Axis> axes;  ///< the axes to write, in this order
  std::string config_yaml;   ///< the daemon's config file's text (empty: not known)
  std::string config_file;   ///< where it was read from
  std::uint64_t lost_samples = 0, gaps = 0, daemon_telemetry_dropped = 0;
  bool complete = true;
  std::string version, revision;
};

/// The entries of `axes` for H5Metadata: channels and units from the daemon's Status at the
/// start, the method from its Status at the end (a tune or select during the record shows
/// there), the AxisInfo from infos (polled here; nullptr: none).
[[nodiscard]] std::vector<H5Axis> h5_axes(const std::vector<std::string>& axes,
                                          const std::string& daemon, const DaemonStatus& start,
                                          const DaemonStatus& end, AxisInfoCache* infos);

/// Writes r's samples of meta.axes (each must be in r) to path, replacing the file. Throws
/// std::runtime_error naming the file (and the HDF5 call) when it cannot.
void write_h5(const TelemetryRecord& r, const std::string& path, const H5Metadata& meta);

}  // namespace nanoloop::daemon::client
