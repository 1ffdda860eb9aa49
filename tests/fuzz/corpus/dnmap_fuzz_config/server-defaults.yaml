server:
  id: dnmap-server                  # name in the status topic; 1..64 bytes of text
  store: dnmap-server.db            # SQLite database (WAL) holding submaps, models and tiles; text
  store_check_s: 10                 # seconds the integrity check of the store at open may take (0: none; unfinished: not a failure); [0, 3600]
  status_period: 1                  # seconds between status samples; (0, 3600]
  model_file: ""                    # shared model (decoder + component sets) trained elsewhere; empty: see bootstrap.mode; text
  latency_log: ""                   # append one JSON line per submap when a tile first includes it (empty: off); text
  max_trainers: 16                  # region trainers held in memory; the least recently used beyond it is saved and rebuilt later; integer in [1, 100000]

dds:
  vendor: fastdds                   # DDS implementation; fastdds | cyclonedds
  domain: -1                        # DDS domain id (-1: ROS_DOMAIN_ID, else 0); integer in [-1, 232]
  profile: ""                       # loopback, lan, or a vendor XML file (empty: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI when set, else loopback; docs/deploy.md); text
  profile_dir: ""                   # folder of the named profiles <vendor>-<name>.xml (empty: the installed share/dnmap/dds); text

security:
  enabled: false                    # DDS-Security: authenticated, access-controlled, encrypted; robots write only as themselves; true | false
  dir: ""                           # PKI folder made by deploy/security/dnmap-pki.sh (CAs, governance, CRL, one folder per identity); text
  identity: server                  # this server's identity: the folder of security.dir holding cert.pem, key.pem, permissions.p7s; text

ros:
  cloud_topic: ""                   # ROS 2 topic of sensor_msgs/msg/PointCloud2 clouds to ingest, e.g. points (empty: off); text
  tf_topic: tf                      # ROS 2 topic of tf2_msgs/msg/TFMessage transforms; text
  tf_static_topic: tf_static        # ROS 2 topic of the static transforms; text
  pose_source: tf                   # what poses the clouds: tf (ros.tf_topic), or odometry (nav_msgs/msg/Odometry on ros.odom_topic, its header.frame_id being ros.map_frame); ros.tf_static_topic is read with either; tf | odometry
  odom_topic: odom                  # ROS 2 topic of nav_msgs/msg/Odometry (ros.pose_source odometry); text
  map_frame: map                    # the frame the clouds are posed in; text
  robot_id: ros2                    # the robot id the ROS 2 clouds are stored under; text

regions:
  size: 50                          # edge of a square region (m); (1, 10000]
  margin: 3                         # overlap of a tile beyond its region (m); [0, regions.size / 2)

update:
  iterations: 10                    # training steps of the update that publishes new submaps (small: latency); integer in [1, 1000000]
  replay_samples: 1500000           # samples kept per region; integer in [1000, 100000000]
  refine_iterations: 3000           # steps a region keeps getting while the server is idle; integer in [0, 100000000]
  refine_chunk: 3000                # steps per refinement update while idle (each publishes a tile; yields to new submaps); integer in [1, 1000000]
  publish_tolerance: 0              # a float row clients hold is re-sent once it moved by more than this (0: every change); [0, 1]
  prefetch_submaps: 16              # accepted submaps sampled ahead on a worker thread, queued or ready (0: none); integer in [0, 1024]
  max_failures: 3                   # failed updates in a row before a region or submap is quarantined (reported in the status); integer in [1, 1000]

bootstrap:
  mode: pretrained                  # pretrained: serve from the first submap with server.model_file (empty: the model shipped in deploy/models); joint: train the shared model on the first submaps; pretrained | joint
  submaps: 6                        # accepted submaps before the shared model is trained; integer in [1, 100000]
  iterations: 1500                  # joint training steps of the shared model; integer in [1, 1000000]
  wait: 10                          # seconds after the first submap before bootstrapping with fewer submaps; (0, 86400]

limits:
  max_points: 1000000               # points per submap; integer in [1, 100000000]
  max_robot_id_length: 64           # robot id length; integer in [1, 1024]
  max_point_range: 300              # largest point range (m); (0, 100000]
  max_distance_from_origin: 20000   # largest sensor distance from the map origin (m); (0, 1e+09]
  max_frame_id_length: 64           # frame id length; integer in [1, 1024]

quota:
  submaps_per_s: 20                 # submaps a robot may send per second, sustained; (0, 1e+06]
  points_per_s: 5e+06               # points a robot may send per second, sustained; (0, 1e+10]
  burst_s: 5                        # seconds of both rates a robot may send at once; (0, 3600]
  max_robots: 256                   # distinct robot ids served (others are rejected); integer in [1, 100000]

store:
  absorb_submaps: 500               # submaps fed to a region before its replay is saved and the submaps it absorbed may be pruned (0: never prune); integer in [0, 10000000]
  quota_gb: 64                      # GB of live store pages beyond which new submaps are refused with a reason (0: no quota); [0, 1e+06]

data:
  first_frame: 0                    # first frame of the sequence to use; integer in [0, 100000000]
  last_frame: -1                    # last frame (inclusive), -1 = the last one; integer in [-1, 100000000]
  step: 1                           # use every step-th frame; integer in [1, 100000]
  pose_file: ""                     # pose file (default DIR/poses.txt or DIR/poses.csv); a path (empty: default)
  calib_file: ""                    # KITTI calib.txt with Tr (default DIR/calib.txt); a path (empty: default)
  holdout: 0                        # K > 1: frames i % K == K - 1 are held out for evaluation (0: none); integer in [0, 100000]
  min_range: 1.5                    # m, closer points are dropped; [0, 1000]
  max_range: 50                     # m, farther points are dropped; (0, 10000]
  min_z: -3                         # m, sensor-frame height below which points are dropped; [-1000, 1000]
  voxel_size: 0.05                  # m, voxel down-sampling of each scan; (0, 10]

sampling:
  surface_samples: 3                # N_S, samples per ray in the +-band_sigmas*s band; integer in [0, 1000]
  free_samples: 6                   # N_F, free-space samples per ray; integer in [0, 1000]
  band_sigmas: 3                    # half-width of the surface band in units of s (paper: 3); (0, 100]
  free_mode: depth_ratio            # uniform sensor..end point, or SHINE's depth ratio; uniform | depth_ratio
  begin_ratio: 0.5                  # depth_ratio mode: lowest ratio; [0, 0.999999]
  end_dist: 1                       # m, depth_ratio mode: reach behind the end point; [0, 100]
  seed: 42                          # sampling seed; integer in [0, 9223372036854775807]

model:
  leaf_size: 0.2                    # m, finest voxel; [0.01, 100]
  feature_levels: 3                 # L, octree levels holding features; integer in [1, 8]
  feature_dim: 8                    # D, feature dimension; integer in [1, 64]
  bits: 8                           # B, bits per corner; integer in [1, 16]
  mode: dnmap                       # feature mode; dnmap | dnmap-discrete | shine | vq | decomposition-naive
  hidden_dim: 32                    # decoder hidden width; integer in [1, 256]
  sigma: 0.05                       # s of Eq. 3 (m); also sets the sampling band; (0, 10]
  seed: 1                           # initialisation seed; integer in [0, 9223372036854775807]
  efficient: true                   # Eq. 14 efficient implementation; true | false
  half_continuous: true             # baked maps store the continuous embeddings at half precision; true | false
  interpolation: trilinear          # corner interpolation (paper: trilinear); trilinear | smoothstep

train:
  iterations: 20000                 # optimisation steps; integer in [0, 100000000]
  batch: 4096                       # samples per step; integer in [1, 10000000]
  lr: 0.01                          # Adam learning rate; (0, 10]
  lr_drop_iteration: 10000          # iteration at which lr is multiplied by lr_drop_factor; integer in [0, 100000000]
  lr_drop_factor: 0.1               # learning-rate decay factor; (0, 1]
  weight_decay: 1e-07               # decoder weight decay; [0, 1]
  eikonal_weight: 0.1               # Eikonal loss weight (Eq. 5); [0, 100]
  freeze_shared: false              # freeze decoder and component sets; true | false
  threads: 0                        # OpenMP threads, 0 = default; integer in [0, 1024]
  beta1: 0.9                        # Adam beta1; [0, 0.999999]
  beta2: 0.99                       # Adam beta2; [0, 0.999999]
  eps: 1e-15                        # Adam epsilon; (0, 1]
  seed: 1                           # batch sampling seed; integer in [0, 9223372036854775807]

mesh:
  resolution: 0.1                   # m, grid spacing (rounded down to divide the leaf); (0, 10]
  method: cubes                     # marching cubes or marching tetrahedra (about 3x the triangles); cubes | tetrahedra
  min_component_triangles: 0        # pieces with fewer triangles are removed; integer in [0, 100000000]
  block_cells: 32                   # cells per block edge (memory bound); integer in [1, 512]

eval:
  sample_count: 10000000            # points sampled on each mesh; integer in [1, 1000000000]
  downsample: 0.02                  # m, voxel down-sampling of both clouds; (0, 10]
  trunc_acc: 0.2                    # m, accuracy distances above are dropped; (0, 1000]
  trunc_com: 2                      # m, completion distances are clamped here; (0, 1000]
  threshold: 0.1                    # m, precision/recall threshold; (0, 1000]
  crop_z_margin: 0.02               # m, GT box widening in z before cropping; [0, 1000]
  seed: 42                          # surface sampling seed; integer in [0, 9223372036854775807]
