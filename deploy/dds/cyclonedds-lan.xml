<?xml version="1.0" encoding="UTF-8" ?>
<!-- Cyclone DDS on a LAN (docs/deploy.md): the interface Cyclone picks (the first multicast-capable one;
     name yours with <NetworkInterface name="eth0"/> on hosts with several), discovery by the standard
     multicast. Where multicast does not pass, set <AllowMulticast>spdp</AllowMulticast> or false and list
     the other hosts: <Discovery><Peers><Peer address="HOST"/></Peers></Discovery>.
     Chosen by name: the programs' dds-profile option, lan. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces><NetworkInterface autodetermine="true"/></Interfaces>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="4MB"/>
      <Watermarks><WhcHigh>8MB</WhcHigh></Watermarks>
    </Internal>
  </Domain>
</CycloneDDS>
