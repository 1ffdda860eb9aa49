<?xml version="1.0" encoding="UTF-8" ?>
<!-- TEST FAULT INJECTION, never for production: Cyclone DDS drops 200 per mille (20 %) of the packets it
     sends (its own test option Internal/Test/XmitLossiness, accepted by Debian's 0.10.2). Not a profile on
     its own: appended to one in a configuration list, e.g.
       CYCLONEDDS_URI=file://deploy/dds/cyclonedds-loopback.xml,file://tests/dds/cyclonedds-loss.xml
     Another rate inline: ...,<Internal><Test><XmitLossiness>50</XmitLossiness></Test></Internal>
     (docs/operations.md, "Loss injection in tests"). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <Internal>
      <Test><XmitLossiness>200</XmitLossiness></Test>
    </Internal>
  </Domain>
</CycloneDDS>
