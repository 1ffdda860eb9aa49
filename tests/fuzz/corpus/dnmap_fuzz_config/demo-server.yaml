# dnmap-server for the demo: one host, three robots, 64-beam scans at 2 Hz each.
# Every key and its range: dnmap-server --print-config
server:
  status_period: 2
regions:
  size: 50
  margin: 3
update:
  iterations: 100
  refine_iterations: 4000
  refine_chunk: 2000
bootstrap:
  submaps: 6
  iterations: 1000
train:
  batch: 4096
