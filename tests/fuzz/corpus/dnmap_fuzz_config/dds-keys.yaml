dds:
  vendor: cyclonedds
  domain: 12
  profile: "my profile.xml"
security:
  dir: /pki
  identity: robot_3
