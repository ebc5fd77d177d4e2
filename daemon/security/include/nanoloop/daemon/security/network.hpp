#pragma once
// What a Cyclone DDS network config (a CYCLONEDDS_URI value) says about the network a
// participant uses: its interfaces, its discovery peers, whether it multicasts. Two users:
// the safe default (files.hpp loopback_only: a daemon without DDS Security runs only on
// loopback) and the systemd IP policy (`nanoloopd --ip-policy FILE`: the unit's
// IPAddressAllow= lines for exactly the hosts Cyclone is configured to talk to).
#include <string>
#include <vector>

namespace nanoloop::daemon::security {

struct NetworkConfig {
  /// <NetworkInterface name=.. / address=..> values (and the old <NetworkInterfaceAddress>).
  std::vector<std::string> interfaces;
  /// A <NetworkInterface> with neither name nor address (autodetermine="true"): Cyclone picks.
  bool autodetermine = false;
  /// <Peer Address=".."/> values as written ("10.0.0.2", "10.0.0.2:7410", "[fe80::1]:7400",
  /// "pc-2").
  std::vector<std::string> peers;
  /// <AllowMulticast> anything but "false" (Cyclone's default is to multicast).
  bool multicast = true;
  /// <SPDPMulticastAddress>, Cyclone's default 239.255.0.1.
  std::string spdp_multicast_address = "239.255.0.1";
  /// Nothing was configured at all (an empty CYCLONEDDS_URI): Cyclone's defaults.
  bool empty = true;
};

/// Reads the config the way Cyclone does (a comma-separated list of file:// URIs, paths or inline
/// XML, later entries adding to earlier ones). Throws SecurityError naming a file it cannot read.
[[nodiscard]] NetworkConfig read_network_config(const std::string& cyclonedds_uri);

/// A loopback interface or address: lo, localhost, 127.x (with or without :port), ::1.
[[nodiscard]] bool loopback_address(const std::string& a);

/// The [Service] drop-in for nanoloopd.service that lets the daemon's sockets reach exactly the
/// config's peers (IPAddressDeny=any is in the unit; this adds IPAddressAllow= lines): every peer
/// (a host name is resolved now, its addresses written with the name in a comment), Cyclone's SPDP
/// multicast group when the config multicasts, and `extra_allow` (address prefixes for the
/// participants multicast discovery finds, e.g. "10.0.0.0/24"). `source` names the config in
/// the header comment. Throws SecurityError naming the value and what is allowed: a config that
/// multicasts with neither peers nor extra prefixes (the policy could only allow "any"), a peer
/// that does not resolve, a prefix that is not an address/length.
[[nodiscard]] std::string ip_policy_dropin(const NetworkConfig& net,
                                           const std::vector<std::string>& extra_allow,
                                           const std::string& source);

}  // namespace nanoloop::daemon::security
