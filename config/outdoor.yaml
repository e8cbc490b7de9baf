# Outdoor LiDAR pair registration (KITTI-like scans).
# ROS 2 params file for register_node (node gpinet_register).
# Node-only keys first (gpinet_ros/ros/node_config.py), then the core sections, which
# mirror gpinet_ros.core.config.profile_config('outdoor') 1:1 (test/ros/test_params.py).
# Floats are written as 1.0: a double parameter refuses an integer.
gpinet_register:
  ros__parameters:
    mode: 'pair'    # 'pair' (source_points + target_points) or 'odometry' (points)
    odom_frame: 'odom'    # odometry frame (REP 105)
    base_frame: ''    # odometry child frame; '' = the cloud's frame
    publish_tf: true    # odometry mode: broadcast odom -> base on /tf (needs tf2_msgs)
    publish_aligned: false    # pair mode: publish aligned_points (the source cloud in the target frame)
    diagnostics_period: 1.0    # seconds between /diagnostics messages
    sync:
      slop: 0.05    # pair clouds whose stamps differ by at most this many seconds
      latch_target: false    # keep the latest target as a fixed reference (a map) and register every source to it
      buffer_size: 10    # clouds kept per input while waiting for a partner
    qos:
      reliable: false    # RELIABLE inputs instead of sensor-data BEST_EFFORT
      depth: 5    # input queue depth
    markers:
      enabled: true    # publish correspondences markers
      max_lines: 500    # cap on lines per namespace (inliers, outliers)
      line_width: 0.02    # line width in metres
    profile: 'outdoor'
    preprocess:
      voxel_size: 0.3
      min_range: 2.0
      max_range: 80.0
      min_points: 100
      max_points: 5000000
    features:
      normal_radius: 0.9
      normal_max_nn: 20
      fpfh_radius: 1.5
      fpfh_max_nn: 40
      num_keypoints: 2000
      seed: 0
    correspondences:
      mutual: false
    nsm:
      inlier_threshold: 0.6
      sigma_d: 0.6
      seed_ratio: 0.1
      max_seeds: 200
      k1: 30
      k2: 20
      power_iterations: 10
      refine_iterations: 20
    estimator:
      method: 'nsm'
      weights: ''
      fallback_to_nsm: false
      device: 'cpu'
      num_threads: 0
    refine:
      icp: 'gicp'
      max_correspondence_distance: 1.0
      max_iterations: 30
      max_correction_deg: 10.0
      max_correction_m: 2.0
    acceptance:
      min_inliers: 12
      min_inlier_ratio: 0.02
      min_agreement: 0.0
    odometry:
      constant_velocity: true
      prior_min_fitness: 0.6
