<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS on a LAN (docs/deploy.md): UDPv4 on every interface, discovery by the standard multicast
     (239.255.0.1); no shared memory, so one profile serves processes on one host and across hosts alike.
     Where multicast does not pass (Wi-Fi access points, some switches), list the other hosts as initial
     peers in the participant below (<initialPeersList><locator><udpv4><address>HOST</address></udpv4>
     </locator></initialPeersList> inside <builtin>). Chosen by name: the programs' dds-profile option, lan. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>dnmap_udp_lan</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="lan" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>dnmap_udp_lan</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
