# CommonRoad vehicle 1 (Ford Escort, commonroad-vehicle-models parameters_vehicle1) for the
# controller and the simulator (ROS 2 parameter file; use with --params or a node's params file).
# Geometry and limits are the library's: wheelbase = lf + lr = 0.88392 + 1.50876 m, steering
# within +-0.91 rad at <= 0.4 rad/s, |acceleration| <= 11.5 m/s^2 (above
# 4.755 m/s the library lowers it to 11.5 * 4.755 / v), top speed 45.8 m/s.
# The GPS antenna is mounted as on the study's robot: 1.25 m ahead of the rear axle, centred.
/**:
  ros__parameters:
    wheelbase: 2.3926800000000004
    gps_offset_forward: 1.25
    gps_offset_left: 0.0
    steering_limit: 0.91
    steering_rate_limit: 0.4
    speed_limit: 45.8
    acceleration_limit: 11.5
    # Simulator: which CommonRoad car a ks/st/mb plant is (plant_model picks the model).
    vehicle: 1
    # Prediction model (MPC and estimator): the linear-tyre single track of this car, from the
    # library's parameters: mass m, centre of gravity l_r = p.b ahead of the rear axle, axle
    # cornering stiffness C = mu C_S m g l_other / L (mu = tire.p_dy1, C_S = -p_ky1 / p_dy1,
    # as vehicle_dynamics_st uses them); a slow disturbance
    # (lateral velocity, yaw rate) growing with the lateral acceleration, learnt over 4 s; a
    # 0.6 s GPS filter (the sweep in docs/evaluation.md, tuned on vehicle 2 at seed 1).
    prediction_model: dynamic
    vehicle_mass: 1225.8878467253344
    cog_to_rear_axle: 1.50876
    cornering_stiffness_front: 166224.8
    cornering_stiffness_rear: 97384.2
    # The actuators of a car not identified yet (mpc-tracker identify, docs/identify.md,
    # replaces them with yours): the middle of real cars' speed loops (0-0.5 s) and servos
    # (0-0.2 s), and a delay at the upper half of 0-0.2 s, where telling too little costs
    # most. On 12 plants of the family (docs/plant_family.md, "The shipped lags") the MPC
    # told nothing (speed loop 0, servo 0.03 s, delay 0) left the lane change on 6 of 12 at
    # 4 m/s and 11 of 11 at 8 m/s; told these it stayed within 12 cm on all 24.
    speed_time_constant: 0.25
    steering_time_constant: 0.1
    delay_compensation: 0.15
    # A weight on the lateral jerk v^2 d(steering)/dt / L: the steering's rate weight grows
    # with v^4 (the cars' 1.0 becomes 2 at 6 m/s, 4-4.6 at 8, 8.5-9.7 at 10, 17-19 at 12). Cars
    # with more delay than told oscillated at speed; with it none of the family's 90 plants
    # left 15 cm at 10-12 m/s (5 did, to 0.49 m), at 3-10 % more median RMS
    # (docs/plant_family.md, "A lateral-jerk weight").
    lateral_jerk_weight: 5.0e-5
    disturbance_time_constant: 4.0
    measurement_filter_time: 0.6
    # The 0.6 s hold at 3 cm of GPS noise (an RTK fix is good to 1-3 cm): the estimator measures
    # the noise from the fixes and shortens the filter in proportion below it (0.2 s at 1 cm,
    # none at 0): a filter also averages the model's errors into the estimate. Screened on 15
    # plants of the family at 2-8 m/s, the best fixed time was 0-0.15 s below 0.5 cm, 0.15-0.3
    # at 1-1.5 cm and 0.3-0.6 at 2 cm (docs/plant_family.md, "a GPS filter that follows the
    # noise").
    measurement_filter_noise: 0.03
    # Below 5 m/s the position is averaged across the heading over 3 m (1 s at 3 m/s, 3 s at
    # 1 m/s, at most 4 s), and the heading's filter follows its own noise (none on an exact
    # heading; the 0.6 s at 5 mrad and more): on the family's 90 plants at 1 m/s the losses to
    # the best baseline fell from 99 of 180 runs to 44, at 2-4 m/s from 17 of 360 to 14, with
    # the lateral disturbance's disturbance_turn_speed (docs/plant_family.md, "Walking pace").
    # The 3 m shrink as the measured heading noise grows, to none at 5 mrad: across the heading
    # the prediction runs on the heading, and a noisy one turns it.
    measurement_filter_distance: 3.0
    measurement_filter_time_limit: 4.0
    measurement_filter_heading_noise: 0.005
