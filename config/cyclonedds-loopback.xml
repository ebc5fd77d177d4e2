<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS pinned to loopback: every participant of nanoloop's tests and demo uses this
     (CYCLONEDDS_URI=file://$PWD/config/cyclonedds-loopback.xml), so no packet leaves the host:
     interface lo, no multicast, the one peer 127.0.0.1 for discovery.
     What it cannot do with Debian's Cyclone DDS 0.10.2: bind the two unicast receive sockets to lo.
     0.10 has no setting for it (the transmit socket is on 127.0.0.1, the receive sockets on
     0.0.0.0, as `ss -uanp` shows), so on a PC with a LAN interface a peer that knows the ports can
     still send to them. nanoloopd accepts this config without DDS Security because it sends
     nothing off the host; on a shared network use DDS Security (README "Securing the lab
     network") or a firewall that drops UDP 7400-7700 from outside. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
      <Peers>
        <Peer Address="127.0.0.1"/>
      </Peers>
    </Discovery>
    <Internal>
      <!-- The largest sample Cyclone reassembles and forwards, either direction. nanoloop's
           largest legitimate sample is a full Telemetry batch (4096 samples of 8 axes, 1.97 MB
           serialized); everything else is below 70 kB. Without this bound a peer could make
           every participant reassemble samples of up to 2 GB before the typed (bounded)
           deserialization drops them. -->
      <MaxSampleSize>4MiB</MaxSampleSize>
    </Internal>
  </Domain>
</CycloneDDS>
