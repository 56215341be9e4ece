rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 14900000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 1066
  topics_with_message_count:
  - topic_metadata:
      name: /odom
      type: nav_msgs/msg/Odometry
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: best_effort
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
    message_count: 155
  - topic_metadata:
      name: /simulator/ground_truth
      type: nav_msgs/msg/Odometry
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
    message_count: 155
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 155
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 150
  - topic_metadata:
      name: /reference_path
      type: nav_msgs/msg/Path
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
    message_count: 1
  - topic_metadata:
      name: /cmd_vel
      type: geometry_msgs/msg/TwistStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
    message_count: 150
  - topic_metadata:
      name: /controller/predicted_path
      type: nav_msgs/msg/Path
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
    message_count: 150
  - topic_metadata:
      name: /controller/reference_horizon
      type: nav_msgs/msg/Path
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
    message_count: 150
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - bag_0.mcap
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 14900000000
    message_count: 1066
  custom_data:
    mpc_tracker.source: mpc-tracker run
    mpc_tracker.parameters: '{"wheelbase": 2.5, "gps_offset_forward": 1.25, "gps_offset_left":
      0.0, "steering_limit": 0.5235987755982988, "speed_limit": 2.0, "steering_rate_limit":
      1.0, "acceleration_limit": 2.0, "horizon_steps": 20, "step_time": 0.1, "state_weights":
      [10.0, 10.0, 20.0], "terminal_weights": [300.0, 300.0, 600.0], "input_weights":
      [0.01, 0.01], "input_rate_weights": [0.1, 1.0], "model": "exact", "discretization":
      "rk4", "solver_max_iterations": 4000, "solver_tolerance": 1e-05, "odom_timeout":
      0.5, "path_durability": "transient_local", "diagnostics_period": 0.1, "mode":
      "realtime", "rate": 50.0, "command_timeout": 0.5, "lockstep_timeout": 5.0, "stop_after":
      0.0, "initial_x": 0.0, "initial_y": 0.0, "initial_yaw": 0.0, "initial_speed":
      0.0, "initial_steering": 0.0, "plant_substeps": 10, "plant_gps_noise_std": 0.0,
      "plant_heading_noise_std": 0.0, "plant_actuation_delay": 0.0, "plant_steering_time_constant":
      0.0, "plant_speed_scale": 1.0, "plant_seed": 0, "ground_truth_log": "", "frame_id":
      "map", "scenario": "study3", "path_file": "", "trajectory_start_time": 0.0,
      "trajectory_sample_time": 0.1, "trajectory_duration": 0.0, "path_speed": 2.0,
      "lateral_acceleration_limit": 2.0, "path_acceleration_limit": 1.0, "path_deceleration_limit":
      1.0, "max_path_distance": 5.0, "goal_tolerance": 0.1, "path_resolution": 0.1,
      "path_smoothing": 0.0, "delay_compensation": 0.0, "measurement_filter_time":
      0.3, "plant_steering_rate_limit": 0.0, "track_speed": 0.0}'
  ros_distro: jazzy
