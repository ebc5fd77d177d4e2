<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS pinned to loopback: every participant of nanoloop's tests and demo uses this
     (CYCLONEDDS_URI=file://$PWD/config/cyclonedds-loopback.xml), so no packet leaves the host:
     interface lo, no multicast, the one peer 127.0.0.1 for discovery. -->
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
  </Domain>
</CycloneDDS>
