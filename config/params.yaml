# Tuned defaults for mpc_tracker (ROS 2 parameter file; every node reads the /** section).
# Units: metres, seconds, radians (REP-103). Ranges and descriptions: mpc_tracker/params.py.
/**:
  ros__parameters:
    # Vehicle: the study's robot (Table 1), antenna 1.25 m ahead of the rear axle.
    wheelbase: 2.5
    gps_offset_forward: 1.25
    gps_offset_left: 0.0
    steering_limit: 0.5235987755982988  # 30 deg
    speed_limit: 2.0
    steering_rate_limit: 1.0
    acceleration_limit: 2.0
    # Body around the rear axle: the default footprint (footprint: [x1, y1, ...] replaces it).
    vehicle_front_overhang: 0.9
    vehicle_rear_overhang: 0.9
    vehicle_width: 1.8
    # Controller: 2 s horizon, exact Jacobians of the RK4 map.
    horizon_steps: 20
    step_time: 0.1
    state_weights: [10.0, 10.0, 20.0]
    terminal_weights: [300.0, 300.0, 600.0]
    input_weights: [0.01, 0.01]
    input_rate_weights: [0.1, 1.0]
    lateral_jerk_weight: 0.0
    model: exact
    discretization: rk4
    solver_max_iterations: 4000
    solver_tolerance: 1.0e-5
    # ROS nodes. Controller: stop on odometry older than this, or stamped further ahead;
    # path QoS (volatile for Nav2).
    odom_timeout: 0.5
    odom_future_tolerance: 0.1
    path_durability: transient_local
    diagnostics_period: 0.1
    # Collision check of the plan on local_costmap/costmap (off: today's behaviour).
    use_costmap: false
    collision_cost_threshold: 100
    costmap_timeout: 1.0
    collision_timeout: 10.0
    # Controller and simulator: hold a PM QoS CPU wake-up latency request (us; -1: none).
    cpu_wakeup_latency_us: -1
    # Drive stack: commands (twist_stamped, twist = unstamped Twist for Jazzy's Nav2,
    # ackermann, both), odometry of the antenna or base_link, frames (REP-105), Nav2
    # FollowPath action name; simulator's TF.
    command_type: twist_stamped
    odometry_point: antenna
    antenna_frame: gps_link
    base_frame: base_link
    follow_path_action: follow_path
    # Controller as a managed (lifecycle) node, brought up by ros2 lifecycle or Nav2.
    lifecycle: false
    # A reference_path message during a FollowPath goal: replace (aborts the goal) or ignore.
    reference_path_during_goal: replace
    publish_tf: true
    # Simulator: realtime at 50 Hz, or lockstep (publishes /clock, deterministic).
    mode: realtime
    rate: 50.0
    command_timeout: 0.5
    lockstep_timeout: 5.0
    lockstep_start_timeout: 60.0
    stop_after: 0.0
    initial_x: 0.0
    initial_y: 0.0
    initial_yaw: 0.0
    initial_speed: 0.0
    initial_steering: 0.0
    plant_substeps: 10
    plant_gps_noise_std: 0.0
    plant_heading_noise_std: 0.0
    plant_actuation_delay: 0.0
    plant_steering_time_constant: 0.0
    plant_speed_scale: 1.0
    plant_seed: 0
    ground_truth_log: ""
    frame_id: map
    # Path publisher: a study run's reference robot as a timed trajectory, or a track or CSV.
    scenario: study3
    path_file: ""
    trajectory_start_time: 0.0
    trajectory_sample_time: 0.1
    trajectory_duration: 0.0
    republish_rate: 0.0
    # Paths: cruise speed, lateral/longitudinal limits of the speed profile, off-path limit.
    path_speed: 2.0
    lateral_acceleration_limit: 2.0
    path_acceleration_limit: 1.0
    path_deceleration_limit: 1.0
    max_path_distance: 5.0
    goal_tolerance: 0.1
    # Nav2's goal checker (judged where goal_tolerance stops the robot: m, rad, latched) and
    # progress checker (the robot must move the radius, m, within the allowance, s).
    xy_goal_tolerance: 0.25
    yaw_goal_tolerance: 0.25
    goal_check_stateful: true
    required_movement_radius: 0.5
    movement_time_allowance: 10.0
    path_resolution: 0.1
    path_smoothing: 0.0
    # Cusps: drive reverse segments (off by default, as Nav2's RPP), their speed limit (m/s),
    # how near a cusp (m along the path) the robot must stop before it changes direction.
    allow_reversing: false
    reverse_speed_limit: 1.0
    cusp_tolerance: 0.1
    # Controller: known actuation delay to compensate (s); GPS filter time constant (s), and
    # across the heading below 2 m / 0.3 s = 6.7 m/s the time 2 m take, up to 2 s
    # (docs/evaluation.md, low speeds); 0: those times at any GPS noise (the car files' 0.03 m
    # shortens them below 3 cm of noise measured from the fixes).
    delay_compensation: 0.0
    measurement_filter_time: 0.3
    measurement_filter_noise: 0.0
    measurement_filter_distance: 2.0
    measurement_filter_time_limit: 2.0
    # Simulator: steering actuator rate limit (0: none). Path publisher: 0 = geometric track.
    plant_steering_rate_limit: 0.0
    track_speed: 0.0
