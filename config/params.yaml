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
    # Controller: 2 s horizon, exact Jacobians of the RK4 map.
    horizon_steps: 20
    step_time: 0.1
    state_weights: [10.0, 10.0, 20.0]
    terminal_weights: [300.0, 300.0, 600.0]
    input_weights: [0.01, 0.01]
    input_rate_weights: [0.1, 1.0]
    model: exact
    discretization: rk4
    solver_max_iterations: 4000
    solver_tolerance: 1.0e-5
