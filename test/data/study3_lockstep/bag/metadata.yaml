rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    mpc_tracker.parameters: '{"wheelbase": 2.5, "gps_offset_forward": 1.25, "gps_offset_left":
      0.0, "steering_limit": 0.5235987755982988, "speed_limit": 2.0, "steering_rate_limit":
      1.0, "acceleration_limit": 2.0, "vehicle_front_overhang": 0.9, "vehicle_rear_overhang":
      0.9, "vehicle_width": 1.8, "horizon_steps": 20, "step_time": 0.1, "state_weights":
      [10.0, 10.0, 20.0], "terminal_weights": [300.0, 300.0, 600.0], "input_weights":
      [0.01, 0.01], "input_rate_weights": [0.1, 1.0], "model": "exact", "discretization":
      "rk4", "solver_max_iterations": 4000, "solver_tolerance": 1e-05, "use_costmap":
      false, "footprint": [], "collision_cost_threshold": 100, "costmap_timeout":
      1.0, "transform_timeout": 1.0, "collision_timeout": 10.0, "odom_timeout": 0.5,
      "odom_future_tolerance": 0.1, "path_durability": "transient_local", "diagnostics_period":
      0.1, "cpu_wakeup_latency_us": -1, "command_type": "twist_stamped", "odometry_point":
      "antenna", "antenna_frame": "gps_link", "base_frame": "base_link", "follow_path_action":
      "follow_path", "lifecycle": false, "reference_path_during_goal": "replace",
      "publish_tf": true, "mode": "realtime", "rate": 50.0, "command_timeout": 0.5,
      "lockstep_timeout": 5.0, "lockstep_start_timeout": 60.0, "stop_after": 0.0,
      "initial_x": 0.0, "initial_y": 0.0, "initial_yaw": 0.0, "initial_speed": 0.0,
      "initial_steering": 0.0, "plant_substeps": 10, "plant_gps_noise_std": 0.0, "plant_heading_noise_std":
      0.0, "plant_actuation_delay": 0.0, "plant_steering_time_constant": 0.0, "plant_speed_scale":
      1.0, "plant_seed": 0, "ground_truth_log": "", "frame_id": "map", "scenario":
      "study3", "path_file": "", "trajectory_start_time": 0.0, "trajectory_sample_time":
      0.1, "trajectory_duration": 0.0, "republish_rate": 0.0, "path_speed": 2.0, "lateral_acceleration_limit":
      2.0, "path_acceleration_limit": 1.0, "path_deceleration_limit": 1.0, "max_path_distance":
      5.0, "goal_tolerance": 0.1, "xy_goal_tolerance": 0.25, "yaw_goal_tolerance":
      0.25, "goal_check_stateful": true, "required_movement_radius": 0.5, "movement_time_allowance":
      10.0, "path_resolution": 0.1, "path_smoothing": 0.0, "undrivable_turn": "follow",
      "allow_reversing": false, "reverse_speed_limit": 1.0, "cusp_tolerance": 0.1,
      "path_max_poses": 200000, "path_max_samples": 1000000, "delay_compensation":
      0.0, "measurement_filter_time": 0.3, "measurement_filter_distance": 2.0, "measurement_filter_time_limit":
      2.0, "steering_time_constant": 0.0, "speed_time_constant": 0.0, "prediction_model":
      "kinematic", "vehicle_mass": 1000.0, "cog_to_rear_axle": 1.25, "cornering_stiffness_front":
      100000.0, "cornering_stiffness_rear": 100000.0, "disturbance_time_constant":
      0.0, "use_measured_twist": "auto", "plant_steering_rate_limit": 0.0, "plant_model":
      "kinematic", "vehicle": 2, "plant_speed_time_constant": 0.0, "plant_acceleration_limit":
      0.0, "plant_steering_limit": 0.0, "plant_integration_step": 0.001, "plant_speed_noise_std":
      0.0, "plant_speed_bias": 0.0, "plant_yaw_rate_noise_std": 0.0, "plant_yaw_inertia_scale":
      1.0, "plant_cornering_stiffness_scale": 1.0, "plant_yaw_rate_bias": 0.0, "track_speed":
      0.0}'
    mpc_tracker.reference: '{"kind": "reference_robot", "initial_state": [-1.0, -1.0,
      5.0], "control": [0.5, 0.3490658503988659]}'
    mpc_tracker.source: mpc-tracker run
  duration:
    nanoseconds: 14900000000
  files:
  - duration:
      nanoseconds: 14900000000
    message_count: 1364
    path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 1364
  relative_file_paths:
  - bag_0.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 190
    topic_metadata:
      name: /clock
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 190
    topic_metadata:
      name: /odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 190
    topic_metadata:
      name: /simulator/ground_truth
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 155
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 187
    topic_metadata:
      name: /controller/steps
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 1
    topic_metadata:
      name: /reference_path
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Path
      type_description_hash: 
        RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
  - message_count: 151
    topic_metadata:
      name: /cmd_vel
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 150
    topic_metadata:
      name: /controller/predicted_path
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Path
      type_description_hash: 
        RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
  - message_count: 150
    topic_metadata:
      name: /controller/reference_horizon
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Path
      type_description_hash: 
        RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
  version: 9
