#include "nanoloop/daemon/security/network.hpp"

#include <arpa/inet.h>
#include <fmt/format.h>
#include <netdb.h>
#include <sys/socket.h>

#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#include "nanoloop/daemon/security/files.hpp"

namespace nanoloop::daemon::security {

namespace {

// The XML texts of a CYCLONEDDS_URI value: files read, inline XML as it is.
std::vector<std::string> config_texts(const std::string& uri) {
  std::vector<std::string> out;
  std::size_t from = 0;
  while (from <= uri.size()) {
    std::size_t end = uri.size();
    std::string rest = uri.substr(from);
    const std::size_t lead = rest.find_first_not_of(" \t\r\n");
    if (lead == std::string::npos) break;
    rest = rest.substr(lead);
    if (rest.front() == '<') {
      // Inline XML runs to the comma after its closing tag.
      const std::size_t close = rest.find("</CycloneDDS>");
      const std::size_t stop = close == std::string::npos ? rest.find(',') : rest.find(',', close);
      out.push_back(rest.substr(0, stop));
      end = stop == std::string::npos ? uri.size() : from + lead + stop;
    } else {
      const std::size_t stop = rest.find(',');
      const std::string item = rest.substr(0, stop);
      end = stop == std::string::npos ? uri.size() : from + lead + stop;
      const std::string path = item.rfind("file://", 0) == 0 ? item.substr(7) : item;
      std::ifstream f(path);
      if (!f) throw SecurityError(fmt::format("{} cannot be read", path));
      std::ostringstream s;
      s << f.rdbuf();
      out.push_back(s.str());
    }
    from = end + 1;
  }
  return out;
}

// "10.0.0.2:7410" -> "10.0.0.2", "[fe80::1]:7400" -> "fe80::1", "udp/10.0.0.2" -> "10.0.0.2".
std::string host_of(std::string a) {
  if (const std::size_t slash = a.find('/');
      slash != std::string::npos && a.find('.') != std::string::npos && slash < a.find('.'))
    a = a.substr(slash + 1);
  if (!a.empty() && a.front() == '[') {
    const std::size_t close = a.find(']');
    return close == std::string::npos ? a : a.substr(1, close - 1);
  }
  const std::size_t colon = a.rfind(':');
  if (colon != std::string::npos && a.find(':') == colon)
    a = a.substr(0, colon);  // host:port, not IPv6
  return a;
}

bool numeric_address(const std::string& a) {
  unsigned char buf[sizeof(in6_addr)];
  return inet_pton(AF_INET, a.c_str(), buf) == 1 || inet_pton(AF_INET6, a.c_str(), buf) == 1;
}

// "10.0.0.0/24", "fe80::/64" or a plain address; the length within the family's bits.
bool address_prefix(const std::string& p) {
  const std::size_t slash = p.find('/');
  const std::string addr = p.substr(0, slash);
  unsigned char buf[sizeof(in6_addr)];
  int bits = 0;
  if (inet_pton(AF_INET, addr.c_str(), buf) == 1)
    bits = 32;
  else if (inet_pton(AF_INET6, addr.c_str(), buf) == 1)
    bits = 128;
  else
    return false;
  if (slash == std::string::npos) return true;
  const std::string len = p.substr(slash + 1);
  if (len.empty() || len.size() > 3 || len.find_first_not_of("0123456789") != std::string::npos)
    return false;
  return std::stoi(len) <= bits;
}

std::vector<std::string> resolve(const std::string& host) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* res = nullptr;
  const int rc = getaddrinfo(host.c_str(), nullptr, &hints, &res);
  if (rc != 0)
    throw SecurityError(fmt::format("peer '{}' does not resolve ({}): write the peer as an address",
                                    host, gai_strerror(rc)));
  std::set<std::string> out;
  for (addrinfo* r = res; r != nullptr; r = r->ai_next) {
    char text[INET6_ADDRSTRLEN] = {};
    const void* src =
        r->ai_family == AF_INET
            ? static_cast<const void*>(&reinterpret_cast<sockaddr_in*>(r->ai_addr)->sin_addr)
            : static_cast<const void*>(&reinterpret_cast<sockaddr_in6*>(r->ai_addr)->sin6_addr);
    if (inet_ntop(r->ai_family, src, text, sizeof text) != nullptr) out.insert(text);
  }
  freeaddrinfo(res);
  return {out.begin(), out.end()};
}

}  // namespace

bool loopback_address(const std::string& raw) {
  if (raw == "lo" || raw == "localhost") return true;
  const std::string a = host_of(raw);
  return a == "::1" || a == "localhost" || a.rfind("127.", 0) == 0;
}

NetworkConfig read_network_config(const std::string& uri) {
  NetworkConfig net;
  static const std::regex comment("<!--[\\s\\S]*?-->");
  static const std::regex iface("<NetworkInterface\\b([^>]*)/?>");
  static const std::regex attr("\\b(name|address)\\s*=\\s*\"([^\"]*)\"");
  static const std::regex old_iface(
      "<NetworkInterfaceAddress>\\s*([^<]*?)\\s*</NetworkInterfaceAddress>");
  static const std::regex peer("<Peer\\b[^>]*\\bAddress\\s*=\\s*\"([^\"]*)\"");
  static const std::regex multicast("<AllowMulticast>\\s*([^<]*?)\\s*</AllowMulticast>");
  static const std::regex spdp("<SPDPMulticastAddress>\\s*([^<]*?)\\s*</SPDPMulticastAddress>");
  for (const std::string& raw : config_texts(uri)) {
    net.empty = false;
    const std::string t = std::regex_replace(raw, comment, "");
    for (auto it = std::sregex_iterator(t.begin(), t.end(), iface); it != std::sregex_iterator();
         ++it) {
      const std::string attrs = (*it)[1].str();
      bool named = false;
      for (auto a = std::sregex_iterator(attrs.begin(), attrs.end(), attr);
           a != std::sregex_iterator(); ++a) {
        named = true;
        net.interfaces.push_back((*a)[2].str());
      }
      if (!named) net.autodetermine = true;
    }
    for (auto it = std::sregex_iterator(t.begin(), t.end(), old_iface);
         it != std::sregex_iterator(); ++it)
      net.interfaces.push_back((*it)[1].str());
    for (auto it = std::sregex_iterator(t.begin(), t.end(), peer); it != std::sregex_iterator();
         ++it)
      net.peers.push_back((*it)[1].str());
    // A later file overrides an earlier one, as in Cyclone.
    for (auto it = std::sregex_iterator(t.begin(), t.end(), multicast);
         it != std::sregex_iterator(); ++it)
      net.multicast = (*it)[1].str() != "false";
    for (auto it = std::sregex_iterator(t.begin(), t.end(), spdp); it != std::sregex_iterator();
         ++it)
      net.spdp_multicast_address = (*it)[1].str();
  }
  return net;
}

std::string ip_policy_dropin(const NetworkConfig& net, const std::vector<std::string>& extra_allow,
                             const std::string& source) {
  for (const std::string& p : extra_allow)
    if (!address_prefix(p))
      throw SecurityError(
          fmt::format("--allow '{}' is not an address prefix (allowed: an IPv4 or IPv6 address, "
                      "optionally /length, e.g. 10.0.0.0/24)",
                      p.substr(0, 64)));
  if (net.multicast && net.peers.empty() && extra_allow.empty())
    throw SecurityError(
        fmt::format("{} discovers by multicast with no <Peers>: the participants it finds can be "
                    "any host, so an IP "
                    "policy would have to allow everything. List the lab's hosts as <Peers> (and "
                    "AllowMulticast false), "
                    "or name their subnet with --allow PREFIX",
                    source));
  std::string out = fmt::format(
      "# nanoloopd's IP policy, generated by `nanoloopd --ip-policy {}`.\n"
      "# Install as /etc/systemd/system/nanoloopd.service.d/10-dds-peers.conf (or "
      "nanoloopd@NAME.service.d/)\n"
      "# and run `systemctl daemon-reload`. The unit denies every address but localhost "
      "(IPAddressDeny=any);\n"
      "# these lines let its DDS sockets reach the hosts the Cyclone config names, nothing else.\n"
      "# Generate it again whenever the Cyclone config's peers change.\n"
      "[Service]\n",
      source);
  std::set<std::string> written{"localhost"};
  auto allow = [&](const std::string& a, const std::string& why) {
    if (!written.insert(a).second) return;
    out += fmt::format("# {}\nIPAddressAllow={}\n", why, a);
  };
  for (const std::string& p : net.peers) {
    if (loopback_address(p)) continue;  // localhost is allowed by the unit
    const std::string host = host_of(p);
    if (numeric_address(host)) {
      allow(host, fmt::format("peer {}", p));
    } else {
      for (const std::string& a : resolve(host))
        allow(a, fmt::format("peer {} (resolved when this was generated)", p));
    }
  }
  if (net.multicast)
    allow(net.spdp_multicast_address,
          "Cyclone's discovery multicast group (AllowMulticast is not false)");
  for (const std::string& p : extra_allow)
    allow(p, "--allow: participants found by multicast discovery");
  if (written.size() == 1)
    out += "# the config names only loopback: the unit's IPAddressAllow=localhost is enough\n";
  return out;
}

}  // namespace nanoloop::daemon::security
