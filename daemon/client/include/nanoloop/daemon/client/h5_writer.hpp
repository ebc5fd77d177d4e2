#pragma once
// The HDF5 file of `nanoloop record --h5`: the same samples as its CSV, one group per axis, and
// what a lab needs to read them later as attributes (units, the daemon, its rate, the config,
// the controllers, nanoloop's version, the loss counts). Written with the HDF5 C library
// (Debian's libhdf5); only this file's .cpp includes it.
//
// Layout (README "HDF5 recordings"):
//   /                 attributes: daemon, domain, rate_hz, samples, lost_samples, gaps,
//                     daemon_telemetry_dropped, nanoloop_version, nanoloop_revision, created_by,
//                     config_yaml and config_file (when given), complete
//   /seq              u64 [n]: the sample numbers (a gap is a lost sample)
//   /<axis>/          attributes: sensor, sensor_unit, actuator, actuator_unit, controller
//   /<axis>/t         f64 [n] loop time [s]          /<axis>/due_ns   u64 [n] CLOCK_MONOTONIC [ns]
//   /<axis>/reference, measurement, error  f64 [n] [sensor_unit]
//   /<axis>/output    f64 [n] [actuator_unit]        /<axis>/state    u8 [n] (legend attribute)
// Every dataset is chunked and written chunk by chunk from the record: no second copy of it.

#include <cstdint>
#include <string>
#include <vector>

#include "nanoloop/daemon/client/telemetry.hpp"

namespace nanoloop::daemon::client {

struct H5Axis {
  std::string name;
  std::string sensor, sensor_unit;
  std::string actuator, actuator_unit;
  std::string controller;  ///< the method the axis ran (Status.axes[].controller)
};

struct H5Metadata {
  std::string daemon;
  std::uint32_t domain = 0;
  double rate_hz = 0.0;      ///< the daemon's configured rate (Status.rate_hz)
  std::vector<H5Axis> axes;  ///< the axes to write, in this order
  std::string config_yaml;   ///< the daemon's config file's text (empty: not known)
  std::string config_file;   ///< where it was read from
  std::uint64_t lost_samples = 0, gaps = 0, daemon_telemetry_dropped = 0;
  bool complete = true;
  std::string version, revision;
};

/// Writes r's samples of meta.axes (each must be in r) to path, replacing the file. Throws
/// std::runtime_error naming the file (and the HDF5 call) when it cannot.
void write_h5(const TelemetryRecord& r, const std::string& path, const H5Metadata& meta);

}  // namespace nanoloop::daemon::client
