#include "nanoloop/daemon/dds/dds.hpp"

#include <fmt/format.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

namespace nanoloop::daemon::dds {

namespace {

dds_duration_t to_duration(std::chrono::nanoseconds d) noexcept {
  return static_cast<dds_duration_t>(d.count());
}

std::string read_file(const std::string& path, const std::string& uri) {
  std::ifstream f(path);
  if (!f)
    throw DdsError(fmt::format("Cyclone DDS config {}: cannot open {}", uri, path),
                   DDS_RETCODE_BAD_PARAMETER);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// One Cyclone domain per domain id per process, shared by the participants made here.
struct DomainRegistry {
  std::mutex mu;
  std::map<dds_domainid_t, std::weak_ptr<Entity>> domains;
};
DomainRegistry& registry() {
  static DomainRegistry r;
  return r;
}

}  // namespace

DdsError::DdsError(const std::string& what, dds_return_t code)
    : std::runtime_error(what), code_(code) {}

dds_return_t check(dds_return_t r, const std::string& what) {
  if (r < 0) throw DdsError(fmt::format("{}: {}", what, dds_strretcode(r)), r);
  return r;
}

void Entity::reset() noexcept {
  if (handle_ > 0) (void)dds_delete(handle_);  // ALREADY_DELETED when a parent went first: fine
  handle_ = 0;
}

const char* to_string(QosKind kind) noexcept {
  switch (kind) {
    case QosKind::kSetpoint:
      return "setpoint";
    case QosKind::kRequest:
      return "request";
    case QosKind::kReply:
      return "reply";
    case QosKind::kTelemetry:
      return "telemetry";
    case QosKind::kStatus:
      return "status";
    case QosKind::kInfo:
      return "info";
  }
  return "?";
}

Qos make_qos(QosKind kind) {
  Qos q(dds_create_qos());
  if (!q) throw DdsError("dds_create_qos: out of memory", DDS_RETCODE_OUT_OF_RESOURCES);
  dds_qos_t* p = q.get();
  dds_qset_durability(p, DDS_DURABILITY_VOLATILE);
  switch (kind) {
    case QosKind::kSetpoint:
      // Only the newest set-point of an axis matters; an older one still queued is stale.
      dds_qset_reliability(p, DDS_RELIABILITY_RELIABLE, to_duration(kMaxBlocking));
      dds_qset_history(p, DDS_HISTORY_KEEP_LAST, 1);
      break;
    case QosKind::kRequest:
    case QosKind::kReply:
      // Every command is answered: none may be overwritten by the next.
      dds_qset_reliability(p, DDS_RELIABILITY_RELIABLE, to_duration(kMaxBlocking));
      dds_qset_history(p, DDS_HISTORY_KEEP_ALL, 0);
      break;
    case QosKind::kTelemetry:
      // A lost batch is counted through Sample.seq, never retransmitted: the loop does not wait.
      dds_qset_reliability(p, DDS_RELIABILITY_BEST_EFFORT, 0);
      dds_qset_history(p, DDS_HISTORY_KEEP_LAST, kTelemetryDepth);
      break;
    case QosKind::kStatus:
      dds_qset_reliability(p, DDS_RELIABILITY_RELIABLE, to_duration(kMaxBlocking));
      dds_qset_history(p, DDS_HISTORY_KEEP_LAST, 1);
      dds_qset_durability(p, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_deadline(p, to_duration(kStatusDeadline));
      break;
    case QosKind::kInfo:
      dds_qset_reliability(p, DDS_RELIABILITY_RELIABLE, to_duration(kMaxBlocking));
      dds_qset_history(p, DDS_HISTORY_KEEP_LAST, 1);
      dds_qset_durability(p, DDS_DURABILITY_TRANSIENT_LOCAL);
      break;
  }
  return q;
}

ReaderLimits reader_limits(QosKind kind) noexcept {
  switch (kind) {
    case QosKind::kSetpoint:  // (daemon, axis): the daemons of a domain times their axes
      return {1024, 1024, 1};
    case QosKind::kRequest:  // keep-all: at most 64 samples (64 KiB of args each) waiting
      return {64, 64, 64};
    case QosKind::kReply:  // (daemon, client): the daemon keeps 64 clients registered
      return {1024, 1024, 256};
    case QosKind::kTelemetry:
      return {4 * kTelemetryDepth, 64, kTelemetryDepth};
    case QosKind::kStatus:
      return {256, 256, 1};
    case QosKind::kInfo:  // (daemon, axis), as kSetpoint
      return {1024, 1024, 1};
  }
  return {256, 256, 256};
}

std::string resolve_config(const std::string& config_uri) {
  std::string uri = config_uri;
  if (uri.empty()) {
    const char* env = std::getenv("CYCLONEDDS_URI");
    if (env != nullptr) uri = env;
  }
  const auto first = uri.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return {};
  uri = uri.substr(first);
  // A list ("file://a.xml,<inline/>") goes to Cyclone as it is, once every file in it is known
  // to open: a missing one is named here, not lost in Cyclone's log.
  if (uri.find(',') != std::string::npos) {
    std::size_t from = 0;
    while (from <= uri.size()) {
      const std::size_t comma = std::min(uri.find(',', from), uri.size());
      std::string item = uri.substr(from, comma - from);
      item.erase(0, std::min(item.size(), item.find_first_not_of(" \t\r\n")));
      if (item.rfind("file://", 0) == 0) (void)read_file(item.substr(7), item);
      from = comma + 1;
    }
    return uri;
  }
  if (uri.front() == '<') return uri;  // inline XML
  const std::string path = uri.rfind("file://", 0) == 0 ? uri.substr(7) : uri;
  return read_file(path, uri);
}

Participant make_participant(dds_domainid_t domain, const std::string& config_uri) {
  if (domain == DDS_DOMAIN_DEFAULT || domain > 230)
    throw DdsError(fmt::format("DDS domain id {} is not allowed (0..230)", domain),
                   DDS_RETCODE_BAD_PARAMETER);
  Participant p;
  p.domain_id_ = domain;
  {
    DomainRegistry& r = registry();
    std::lock_guard lock(r.mu);
    std::shared_ptr<Entity> d = r.domains[domain].lock();
    if (!d) {
      const std::string config = resolve_config(config_uri);
      const dds_entity_t h = dds_create_domain(domain, config.c_str());
      if (h == DDS_RETCODE_PRECONDITION_NOT_MET) {
        // Created outside this registry (a plain dds_create_participant): use it as it is.
      } else {
        check(h, fmt::format("dds_create_domain {} (config {})", domain,
                             config_uri.empty() ? "$CYCLONEDDS_URI" : config_uri));
        d = std::make_shared<Entity>(h);
        r.domains[domain] = d;
      }
    }
    p.domain_ = std::move(d);
  }
  p.participant_ = Entity(check(dds_create_participant(domain, nullptr, nullptr),
                                fmt::format("dds_create_participant on domain {}", domain)));
  return p;
}

Entity create_topic(const Participant& p, const dds_topic_descriptor_t* descriptor,
                    const char* name) {
  return Entity(check(dds_create_topic(p.get(), descriptor, name, nullptr, nullptr),
                      fmt::format("dds_create_topic {}", name)));
}

namespace detail {

namespace {
void set_partitions(dds_qos_t* q, const std::vector<std::string>& partitions) {
  if (partitions.empty()) return;
  std::vector<const char*> ps;
  for (const std::string& s : partitions) ps.push_back(s.c_str());
  dds_qset_partition(q, static_cast<uint32_t>(ps.size()), ps.data());
}
}  // namespace

Entity create_writer(const Participant& p, dds_entity_t topic, QosKind kind,
                     const std::vector<std::string>& partitions) {
  const Qos q = make_qos(kind);
  set_partitions(q.get(), partitions);
  return Entity(check(dds_create_writer(p.get(), topic, q.get(), nullptr),
                      fmt::format("dds_create_writer ({} QoS)", to_string(kind))));
}

Entity create_reader(const Participant& p, dds_entity_t topic, QosKind kind,
                     const std::vector<std::string>& partitions) {
  const Qos q = make_qos(kind);
  const ReaderLimits l = reader_limits(kind);
  dds_qset_resource_limits(q.get(), l.max_samples, l.max_instances, l.max_samples_per_instance);
  set_partitions(q.get(), partitions);
  return Entity(check(dds_create_reader(p.get(), topic, q.get(), nullptr),
                      fmt::format("dds_create_reader ({} QoS)", to_string(kind))));
}

void write(dds_entity_t writer, const void* sample, bool flush, const char* topic_name) {
  check(dds_write(writer, sample), fmt::format("dds_write {}", topic_name));
  if (flush) (void)dds_write_flush(writer);  // a no-op unless Internal/WriteBatch is on
}

std::uint32_t matched(dds_entity_t entity, bool writer) {
  if (writer) {
    dds_publication_matched_status_t s{};
    check(dds_get_publication_matched_status(entity, &s), "dds_get_publication_matched_status");
    return s.current_count;
  }
  dds_subscription_matched_status_t s{};
  check(dds_get_subscription_matched_status(entity, &s), "dds_get_subscription_matched_status");
  return s.current_count;
}

bool wait_matched(dds_entity_t entity, bool writer, std::uint32_t n,
                  std::chrono::milliseconds timeout) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (matched(entity, writer) >= n) return true;
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

}  // namespace detail

Waitset::Waitset(const Participant& p)
    : waitset_(check(dds_create_waitset(p.get()), "dds_create_waitset")),
      guard_(check(dds_create_guardcondition(p.get()), "dds_create_guardcondition")) {
  check(dds_waitset_attach(waitset_.get(), guard_.get(), 0), "dds_waitset_attach guard");
}

void Waitset::attach(dds_entity_t reader) {
  Entity c(check(dds_create_readcondition(reader, DDS_ANY_STATE), "dds_create_readcondition"));
  check(dds_waitset_attach(waitset_.get(), c.get(), static_cast<dds_attach_t>(reader)),
        "dds_waitset_attach");
  conditions_.push_back(std::move(c));
}

std::size_t Waitset::wait(std::chrono::milliseconds timeout, dds_entity_t* ready, std::size_t max) {
  std::vector<dds_attach_t> xs(conditions_.size() + 1);
  const dds_return_t n =
      check(dds_waitset_wait(waitset_.get(), xs.data(), xs.size(), to_duration(timeout)),
            "dds_waitset_wait");
  std::size_t out = 0;
  for (dds_return_t i = 0; i < n && static_cast<std::size_t>(i) < xs.size(); ++i) {
    const dds_attach_t x = xs[static_cast<std::size_t>(i)];
    if (x == 0) {
      (void)dds_set_guardcondition(guard_.get(), false);
      continue;
    }
    if (out < max) ready[out++] = static_cast<dds_entity_t>(x);
  }
  return out;
}

void Waitset::wake() { (void)dds_set_guardcondition(guard_.get(), true); }

}  // namespace nanoloop::daemon::dds
