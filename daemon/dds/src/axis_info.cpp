#include "nanoloop/daemon/dds/axis_info.hpp"

#include <fmt/format.h>

#include <stdexcept>

#include "nanoloop/daemon/dds/dds.hpp"
#include "nanoloop/daemon/dds/protocol.hpp"

namespace nanoloop::daemon::dds {

namespace c = nanoloop::controllers;

namespace {

template <class Seq, class T>
void point(Seq& seq, std::vector<T>& v, std::size_t bound, const char* what) {
  if (v.size() > bound)
    throw std::length_error(
        fmt::format("AxisInfo.{}: {} elements; allowed: at most {}", what, v.size(), bound));
  seq._maximum = seq._length = static_cast<std::uint32_t>(v.size());
  seq._buffer = v.data();
  seq._release = false;
}

template <class Seq>
std::vector<double> doubles(const Seq& s) {
  return {s._buffer, s._buffer + s._length};
}

}  // namespace

std::unique_ptr<AxisInfoMessage> make_axis_info(const std::string& daemon, const std::string& axis,
                                                std::uint64_t revision,
                                                const ControllerInfo& info) {
  auto out = std::make_unique<AxisInfoMessage>();
  nanoloop_msg_AxisInfo& m = out->msg;
  put_cut(m.daemon, daemon);
  put_cut(m.axis, axis);
  m.revision = revision;
  put_cut(m.method, info.method);
  for (const ParamValue& p : info.parameters) {
    nanoloop_msg_InfoParam q{};
    put_cut(q.key, p.key);
    q.value = p.value;
    put_cut(q.unit, p.unit);
    out->params.push_back(q);
  }
  point(m.parameters, out->params, 256, "parameters");
  const c::RuntimeCoefficients& k = info.coefficients;
  const auto n = static_cast<std::size_t>(k.n);
  m.order = static_cast<std::uint16_t>(k.n);
  out->a.assign(k.A.begin(), k.A.begin() + static_cast<std::ptrdiff_t>(n * n));
  out->b.assign(k.B.begin(), k.B.begin() + static_cast<std::ptrdiff_t>(n * 2));
  out->c.assign(k.C.begin(), k.C.begin() + static_cast<std::ptrdiff_t>(n));
  point(m.a, out->a, 144, "a");
  point(m.b, out->b, 24, "b");
  point(m.c, out->c, 12, "c");
  m.d_reference = k.D[0];
  m.d_measurement = k.D[1];
  m.dt_s = k.dt_s;
  for (const c::FilterSection& f : info.filters) {
    nanoloop_msg_InfoFilter g{};
    put_cut(g.kind, f.kind == c::FilterSection::Kind::kNotch ? "notch" : "low-pass");
    g.f_hz = f.f_hz;
    g.depth_db = f.depth_db;
    g.width_hz = f.width_hz;
    g.zeta = f.zeta;
    out->filters.push_back(g);
  }
  point(m.filters, out->filters, 6, "filters");
  m.rate_hz = info.rate_hz;
  m.reference_min = info.limits.ref_min;
  m.reference_max = info.limits.ref_max;
  m.slew_per_s = info.limits.slew_per_s;
  m.output_min = info.output.min;
  m.output_max = info.output.max;
  m.following_error_max = info.following_error_max;
  m.saturation_max_s = info.saturation_max_s;
  put_cut(m.plant_kind, info.plant_kind);
  out->num = info.plant.num().ascending();
  out->den = info.plant.den().ascending();
  point(m.plant_num, out->num, 64, "plant_num");
  point(m.plant_den, out->den, 64, "plant_den");
  m.plant_delay_s = info.plant.delay_s();
  return out;
}

ControllerInfo from_axis_info(const nanoloop_msg_AxisInfo& m) {
  ControllerInfo i;
  i.method = from(m.method);
  for (std::uint32_t k = 0; k < m.parameters._length; ++k) {
    const nanoloop_msg_InfoParam& p = m.parameters._buffer[k];
    i.parameters.push_back({from(p.key), p.value, from(p.unit)});
  }
  const std::size_t n = m.order;
  if (n > static_cast<std::size_t>(c::kMaxRuntimeOrder) || m.a._length != n * n ||
      m.b._length != n * 2 || m.c._length != n)
    throw std::invalid_argument(
        fmt::format("AxisInfo {}/{}: order {} with {} A, {} B, {} C coefficients; allowed: order "
                    "<= {} with order^2, 2 order, order",
                    sanitize(from(m.daemon)), sanitize(from(m.axis)), n, m.a._length, m.b._length,
                    m.c._length, c::kMaxRuntimeOrder));
  c::RuntimeCoefficients& k = i.coefficients;
  k.n = static_cast<int>(n);
  std::copy(m.a._buffer, m.a._buffer + n * n, k.A.begin());
  std::copy(m.b._buffer, m.b._buffer + n * 2, k.B.begin());
  std::copy(m.c._buffer, m.c._buffer + n, k.C.begin());
  k.D = {m.d_reference, m.d_measurement};
  k.dt_s = m.dt_s;
  k.limits = {m.output_min, m.output_max};
  for (std::uint32_t f = 0; f < m.filters._length; ++f) {
    const nanoloop_msg_InfoFilter& g = m.filters._buffer[f];
    c::FilterSection s;
    s.kind =
        from(g.kind) == "notch" ? c::FilterSection::Kind::kNotch : c::FilterSection::Kind::kLowPass;
    s.f_hz = g.f_hz;
    s.depth_db = g.depth_db;
    s.width_hz = g.width_hz;
    s.zeta = g.zeta;
    i.filters.push_back(s);
  }
  i.rate_hz = m.rate_hz;
  i.limits = {m.reference_min, m.reference_max, m.slew_per_s};
  i.output = k.limits;
  i.following_error_max = m.following_error_max;
  i.saturation_max_s = m.saturation_max_s;
  i.plant_kind = from(m.plant_kind);
  if (m.plant_den._length == 0)
    throw std::invalid_argument(fmt::format("AxisInfo {}/{}: an empty plant denominator",
                                            sanitize(from(m.daemon)), sanitize(from(m.axis))));
  i.plant = c::TransferFunction(c::Polynomial(doubles(m.plant_num)),
                                c::Polynomial(doubles(m.plant_den)), m.plant_delay_s);
  return i;
}

}  // namespace nanoloop::daemon::dds
