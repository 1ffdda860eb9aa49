# Shard 1 of a two-host map (docs/scaling.md): trains and publishes its regions against the model that
# shard-0 publishes.
# Run: dnmap-server --config shard-1.yaml --dds-profile lan (or dnmap-shard@1.service)
server:
  id: shard-1
  store: /var/lib/dnmap/shard-1.db
shards:
  ids: shard-0,shard-1
  model_authority: shard-0
  replicas: 2          # each region on both hosts: the other serves it while its owner is down
  liveliness_s: 3
regions:
  size: 50
  margin: 3
