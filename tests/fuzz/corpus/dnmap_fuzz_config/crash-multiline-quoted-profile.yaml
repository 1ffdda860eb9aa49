server:
  id: dnmap-server  # text: name in the status topic
  store: dnmap-server.db  # text: SQLite database (WAL) holding submaps, models and tiles
  store_check_s: 10  # (0, 3600]: seconds the integrity check of the store at open may take (0: none; unfinished: not a failure)
  status_period: 1  # (0, 3600]: seconds between status samples
  model_file: ""  # text: shÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿÿared model (decoder + component sets) trained elsewhere; empty: see bootstrap.mode
  latency_log: ""  # text: append one JSON line per submap when a tile first includes it (empty: off)

dds:
  vendor: fastdds  # fastdds | cyclonedds: DDS implementation
  domain: -1  # integer in [-1, 232]: DDS domain id (-1: ROS_DOMAIN_ID, else 0)
  profile: '"  # text: loopback, lan, or a vendor XML file (empty: FASTRTPS_DEFAULT_PROFILES_FILE or CYCLONEDDS_URI when%%%%%%%%%%%%%%%%%%%%%%%%%%% set, else loopback; docs/deploy.md)
  profile_dir: ""  # text: folder of the named profiles <vendor>-<name>.xml (empty: the installed share/dnmap/dds)

security:
  enabled: false  # false | true: DDS-Security: aut key.pem, permissions.p7s

ros:
  cloud_topic: ""  # text: ROS 2 topic of sensor_msgs/msg/PointCloud2 clouds to ingest, e.g. points (empty: off)
  tf_topic: tf  # text: ROS 2 topic of tf2_msgs/msg/TFMessage transforms
  tf_static_topic: tf_static  # text: ROS 2 topic of the static transforms
  map_frame: map  # text: the frame the clouds are posed in
  robot_id: ros2  # text: the robot id the ROS 2 clouds are stored under

regions:
  size: 50  # (1, 10000]: edge of a square region (m)
  margin: 3  # [0, regions.size / 2): overlap of a tile beyond its region (m)

update:
  iterations: 100  # integer in [1, 1000000]: training steps per tile update
  replay_samples: 1500000  # integer in [1000, 100000000]: samples kepu per region
  refine_iterations: 3000  # integer in [0, 100000000]: steps a region keeps getting while the server is idle
  refine_chunk: 500  # integer in [1, 1000000]: steps per refinement update while ie file (default DIR/poses.txt or DIR/poses.csv); a path (empty: default)
  calib_file: ""                    # KITTI calib.txt with Tr (default DIR/calib.txt); a path (empty: default)
  holdout: 0                        # K > 1: fra    # samples per step; integer in [1, 10000000]
  lr: 0.01                          # Adam learning rate; (0, 10]
  lr_drop_iteration: 10000          # iteration at which lr is multiplied by lr_drop_factor; integer in [0, 100000000]
  lr_drop_factor: 0.1             # surface sampling seed; integer in [0, 9223372036854775807]
