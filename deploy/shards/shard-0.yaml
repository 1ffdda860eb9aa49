# Shard 0 of a two-host map (docs/scaling.md), the model authority: it installs the shipped shared model
# and publishes it; shard-1 follows it. Every shard uses the same regions.* and model.* keys.
# Run: dnmap-server --config shard-0.yaml --dds-profile lan (or dnmap-shard@0.service)
server:
  id: shard-0
  store: /var/lib/dnmap/shard-0.db
shards:
  ids: shard-0,shard-1
  model_authority: shard-0
  replicas: 2          # each region on both hosts: the other serves it while its owner is down
  liveliness_s: 3
regions:
  size: 50
  margin: 3
