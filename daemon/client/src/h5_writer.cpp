#include "nanoloop/daemon/client/h5_writer.hpp"

#include <fmt/format.h>
#include <hdf5.h>

#include <algorithm>
#include <functional>
#include <stdexcept>

namespace nanoloop::daemon::client {

namespace {

/// Samples per chunk (and per write): 64 Ki doubles = 512 KiB per dataset and buffer.
constexpr std::size_t kChunk = std::size_t{1} << 16;

/// An HDF5 handle closed by its own H5?close when it goes.
class Handle {
 public:
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  ~Handle() {
    if (id_ >= 0) (void)close_(id_);
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  [[nodiscard]] hid_t get() const noexcept { return id_; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

class Writer {
 public:
  explicit Writer(std::string path) : path_(std::move(path)) {}

  hid_t check(hid_t id, const char* what) const {
    if (id < 0)
      throw std::runtime_error(fmt::format("cannot write {}: HDF5 {} failed", path_, what));
    return id;
  }
  void ok(herr_t rc, const std::string& what) const {
    if (rc < 0)
      throw std::runtime_error(fmt::format("cannot write {}: HDF5 {} failed", path_, what));
  }

  /// A variable-length UTF-8 string (h5py reads it as str).
  void attr_string(hid_t obj, const char* name, const std::string& value) const {
    const Handle type(check(H5Tcopy(H5T_C_S1), "H5Tcopy"), H5Tclose);
    ok(H5Tset_size(type.get(), H5T_VARIABLE), "H5Tset_size");
    ok(H5Tset_cset(type.get(), H5T_CSET_UTF8), "H5Tset_cset");
    const Handle space(check(H5Screate(H5S_SCALAR), "H5Screate"), H5Sclose);
    const Handle a(check(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                         "H5Acreate2"),
                   H5Aclose);
    const char* p = value.c_str();
    ok(H5Awrite(a.get(), type.get(), &p), fmt::format("writing attribute {}", name));
  }
  /// A 1-D (cols 0) or 2-D array of doubles, row-major.
  void attr_doubles(hid_t obj, const char* name, const std::vector<double>& v, std::size_t rows,
                    std::size_t cols = 0) const {
    const hsize_t dims[2] = {rows, cols};
    const Handle space(
        check(H5Screate_simple(cols == 0 ? 1 : 2, dims, nullptr), "H5Screate_simple"), H5Sclose);
    const Handle a(
        check(H5Acreate2(obj, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
              "H5Acreate2"),
        H5Aclose);
    if (!v.empty())
      ok(H5Awrite(a.get(), H5T_NATIVE_DOUBLE, v.data()), fmt::format("writing attribute {}", name));
  }
  template <class T>
  void attr_scalar(hid_t obj, const char* name, hid_t type, T value) const {
    const Handle space(check(H5Screate(H5S_SCALAR), "H5Screate"), H5Sclose);
    const Handle a(
        check(H5Acreate2(obj, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT), "H5Acreate2"),
        H5Aclose);
    ok(H5Awrite(a.get(), type, &value), fmt::format("writing attribute {}", name));
  }

  /// A chunked 1-D dataset of n values of file type `type` (memory type mem_type, elements of
  /// size `size`), filled kChunk at a time by fill(k0, count, buffer).
  template <class T>
  void dataset(hid_t group, const char* name, hid_t type, hid_t mem_type, std::size_t n,
               const std::function<void(std::size_t, std::size_t, T*)>& fill,
               const std::string& unit) const {
    const hsize_t dims[1] = {n};
    const hsize_t maxdims[1] = {H5S_UNLIMITED};
    const Handle space(check(H5Screate_simple(1, dims, maxdims), "H5Screate_simple"), H5Sclose);
    const Handle props(check(H5Pcreate(H5P_DATASET_CREATE), "H5Pcreate"), H5Pclose);
    const hsize_t chunk[1] = {std::clamp<std::size_t>(n, 1, kChunk)};
    ok(H5Pset_chunk(props.get(), 1, chunk), "H5Pset_chunk");
    const Handle d(
        check(H5Dcreate2(group, name, type, space.get(), H5P_DEFAULT, props.get(), H5P_DEFAULT),
              "H5Dcreate2"),
        H5Dclose);
    if (!unit.empty()) attr_string(d.get(), "unit", unit);
    buffer_.resize(std::min(n, kChunk) * sizeof(T));
    T* buf = reinterpret_cast<T*>(buffer_.data());
    for (std::size_t k0 = 0; k0 < n; k0 += kChunk) {
      const std::size_t count = std::min(kChunk, n - k0);
      fill(k0, count, buf);
      const hsize_t start[1] = {k0};
      const hsize_t cnt[1] = {count};
      const Handle file_space(check(H5Dget_space(d.get()), "H5Dget_space"), H5Sclose);
      ok(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start, nullptr, cnt, nullptr),
         "H5Sselect_hyperslab");
      const Handle mem_space(check(H5Screate_simple(1, cnt, nullptr), "H5Screate_simple"),
                             H5Sclose);
      ok(H5Dwrite(d.get(), mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, buf),
         fmt::format("writing {}", name));
    }
  }

 private:
  std::string path_;
  mutable std::vector<unsigned char> buffer_;
};

}  // namespace

std::vector<H5Axis> h5_axes(const std::vector<std::string>& axes, const std::string& daemon,
                            const DaemonStatus& start, const DaemonStatus& end,
                            AxisInfoCache* infos) {
  if (infos != nullptr) infos->poll();
  std::vector<H5Axis> out;
  for (const std::string& ax : axes) {
    H5Axis h{ax, "", "", "", "", "", std::nullopt, 0};
    if (const AxisStatus* st = start.find_axis(ax)) {
      h.sensor = st->sensor;
      h.sensor_unit = st->sensor_unit;
      h.actuator = st->actuator;
      h.actuator_unit = st->actuator_unit;
      h.controller = st->controller;
    }
    if (const AxisStatus* st = end.find_axis(ax)) h.controller = st->controller;
    if (infos != nullptr)
      if (const AxisInfoCache::Entry* e = infos->find(daemon, ax)) {
        h.info = e->info;
        h.info_revision = e->revision;
      }
    out.push_back(std::move(h));
  }
  return out;
}

void write_h5(const TelemetryRecord& r, const std::string& path, const H5Metadata& meta) {
  std::vector<std::size_t> idx;
  for (const H5Axis& a : meta.axes) {
    const auto i = r.axis_index(a.name);
    if (!i)
      throw std::runtime_error(fmt::format("no axis '{}' in the telemetry (axes: {})", a.name,
                                           fmt::join(r.axis_names(), ", ")));
    idx.push_back(*i);
  }
  // Errors are reported here, with the file's name, not printed by the library.
  (void)H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const Writer w(path);
  const Handle file(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
  if (file.get() < 0)
    throw std::runtime_error(fmt::format("cannot write {}: HDF5 could not create it", path));
  const hid_t root = file.get();
  const std::size_t n = r.size();
  w.attr_string(root, "daemon", meta.daemon);
  w.attr_scalar(root, "domain", H5T_NATIVE_UINT32, meta.domain);
  w.attr_scalar(root, "rate_hz", H5T_NATIVE_DOUBLE, meta.rate_hz);
  w.attr_scalar(root, "decimate", H5T_NATIVE_UINT32, meta.decimate);
  w.attr_scalar(root, "samples", H5T_NATIVE_UINT64, std::uint64_t{n});
  w.attr_scalar(root, "lost_samples", H5T_NATIVE_UINT64, meta.lost_samples);
  w.attr_scalar(root, "gaps", H5T_NATIVE_UINT64, meta.gaps);
  w.attr_scalar(root, "daemon_telemetry_dropped", H5T_NATIVE_UINT64, meta.daemon_telemetry_dropped);
  w.attr_scalar(root, "complete", H5T_NATIVE_UINT8,
                static_cast<std::uint8_t>(meta.complete ? 1 : 0));
  w.attr_string(root, "nanoloop_version", meta.version);
  w.attr_string(root, "nanoloop_revision", meta.revision);
  w.attr_string(root, "created_by", meta.created_by);
  w.attr_string(root, "axes",
                fmt::format("{}", fmt::join(
                                      [&] {
                                        std::vector<std::string> names;
                                        for (const H5Axis& a : meta.axes) names.push_back(a.name);
                                        return names;
                                      }(),
                                      ",")));
  if (!meta.config_yaml.empty()) {
    w.attr_string(root, "config_yaml", meta.config_yaml);
    w.attr_string(root, "config_file", meta.config_file);
  }
  w.dataset<std::uint64_t>(
      root, "seq", H5T_STD_U64LE, H5T_NATIVE_UINT64, n,
      [&](std::size_t k0, std::size_t c, std::uint64_t* b) {
        for (std::size_t k = 0; k < c; ++k) b[k] = r.seq(k0 + k);
      },
      "");
  for (std::size_t i = 0; i < idx.size(); ++i) {
    const H5Axis& a = meta.axes[i];
    const std::size_t ax = idx[i];
    const Handle g(w.check(H5Gcreate2(root, a.name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
                           "H5Gcreate2"),
                   H5Gclose);
    w.attr_string(g.get(), "sensor", a.sensor);
    w.attr_string(g.get(), "sensor_unit", a.sensor_unit);
    w.attr_string(g.get(), "actuator", a.actuator);
    w.attr_string(g.get(), "actuator_unit", a.actuator_unit);
    w.attr_string(g.get(), "controller", a.controller);
    if (a.info) {
      const controllers::RuntimeCoefficients& k = a.info->coefficients;
      const auto order = static_cast<std::size_t>(k.n);
      w.attr_scalar(g.get(), "controller_order", H5T_NATIVE_INT32, std::int32_t{k.n});
      w.attr_doubles(g.get(), "controller_A",
                     {k.A.begin(), k.A.begin() + static_cast<std::ptrdiff_t>(order * order)}, order,
                     order);
      w.attr_doubles(g.get(), "controller_B",
                     {k.B.begin(), k.B.begin() + static_cast<std::ptrdiff_t>(order * 2)}, order, 2);
      w.attr_doubles(g.get(), "controller_C",
                     {k.C.begin(), k.C.begin() + static_cast<std::ptrdiff_t>(order)}, order);
      w.attr_doubles(g.get(), "controller_D", {k.D[0], k.D[1]}, 2);
      w.attr_scalar(g.get(), "controller_dt_s", H5T_NATIVE_DOUBLE, k.dt_s);
      w.attr_scalar(g.get(), "controller_revision", H5T_NATIVE_UINT64, a.info_revision);
      w.attr_string(g.get(), "controller_info", to_json(*a.info).dump());
      for (const ParamValue& p : a.info->parameters) {
        const std::string key = "parameter." + p.key;
        w.attr_scalar(g.get(), key.c_str(), H5T_NATIVE_DOUBLE, p.value);
        w.attr_string(g.get(), (key + ".unit").c_str(), p.unit);
      }
    }
    w.dataset<double>(
        g.get(), "t", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n,
        [&](std::size_t k0, std::size_t c, double* b) {
          for (std::size_t k = 0; k < c; ++k) b[k] = r.t_s(k0 + k);
        },
        "s");
    w.dataset<std::uint64_t>(
        g.get(), "due_ns", H5T_STD_U64LE, H5T_NATIVE_UINT64, n,
        [&](std::size_t k0, std::size_t c, std::uint64_t* b) {
          for (std::size_t k = 0; k < c; ++k) b[k] = r.due_ns(k0 + k);
        },
        "ns");
    const auto column = [&](const char* name,
                            double (TelemetryRecord::*get)(std::size_t, std::size_t) const noexcept,
                            const std::string& unit) {
      w.dataset<double>(
          g.get(), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n,
          [&](std::size_t k0, std::size_t c, double* b) {
            for (std::size_t k = 0; k < c; ++k) b[k] = (r.*get)(k0 + k, ax);
          },
          unit);
    };
    column("reference", &TelemetryRecord::reference, a.sensor_unit);
    column("measurement", &TelemetryRecord::measurement, a.sensor_unit);
    column("error", &TelemetryRecord::error, a.sensor_unit);
    column("output", &TelemetryRecord::output, a.actuator_unit);
    w.dataset<std::uint8_t>(
        g.get(), "state", H5T_STD_U8LE, H5T_NATIVE_UINT8, n,
        [&](std::size_t k0, std::size_t c, std::uint8_t* b) {
          for (std::size_t k = 0; k < c; ++k) b[k] = r.state(k0 + k, ax);
        },
        "");
    const Handle st(w.check(H5Dopen2(g.get(), "state", H5P_DEFAULT), "H5Dopen2"), H5Dclose);
    w.attr_string(st.get(), "legend", "0 DISABLED, 1 ARMED, 2 RUNNING, 3 FAULT");
  }
  w.ok(H5Fflush(root, H5F_SCOPE_GLOBAL), "H5Fflush");
}

}  // namespace nanoloop::daemon::client
