# dnmap-server for the short demo that ctest runs (label integration): the same service as
# demo-server.yaml with a smaller training budget, so that five scans per robot map in about a minute.
# Every key and its range: dnmap-server --print-config
server:
  status_period: 1
regions:
  size: 50
  margin: 3
update:
  iterations: 100
  refine_iterations: 300
  refine_chunk: 300
bootstrap:
  submaps: 6
  iterations: 500
train:
  batch: 4096
