<?xml version="1.0" encoding="UTF-8" ?>
<!-- Cyclone DDS on a LAN (docs/deploy.md): the interface Cyclone picks (the first multicast-capable one;
     name yours with <NetworkInterface name="eth0"/> on hosts with several), discovery by the standard
     multicast. Data goes unicast (AllowMulticast spdp: multicast for discovery only): Fast DDS 2.9.1 writers
     abort (an assertion in their transport statistics, OutputTrafficManager) as soon as two Cyclone
     readers of one topic advertise a shared multicast locator and the writer picks it. Where multicast does
     not pass at all, set AllowMulticast to false and list the other hosts:
     <Discovery><Peers><Peer address="HOST"/></Peers></Discovery>.
     Chosen by name: the programs' dds-profile option, lan. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces><NetworkInterface autodetermine="true"/></Interfaces>
      <AllowMulticast>spdp</AllowMulticast>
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
