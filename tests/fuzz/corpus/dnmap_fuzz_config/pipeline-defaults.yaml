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
  batch: 8192                       # samples per step; integer in [1, 10000000]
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
