# The plant family of issue 19: the cars the controller is judged on (`mpc-tracker compare
# --plant-family config/plant_family.yaml`; docs/plant_family.md). Each sample of a vehicle draws
# every range below uniformly, from a generator seeded by (--seed, vehicle, sample, parameter
# name) alone, so sample i is the same at any --family-size. Read by mpc_tracker/sim/family.py.
#
# Ranges of the simulated car (the simulator's plant_* parameters), and why:
ranges:
  # Speed loop (engine, brakes, a drive controller): real cars take 0.2-0.6 s; 0 (a speed that
  # follows the command at once) is the ideal-actuator case the old tables were measured with.
  plant_speed_time_constant: [0.0, 0.5]
  # Steering servo: 0.05-0.3 s on real cars (Autoware's default steer_tau is 0.27 s).
  plant_steering_time_constant: [0.0, 0.2]
  # Command-to-wheels delay (bus, drive controller, the controller's own computing).
  plant_actuation_delay: [0.0, 0.2]
  # Load: passengers and cargo move the yaw inertia (I_z of the CommonRoad car)...
  plant_yaw_inertia_scale: [0.8, 1.3]
  # ...and tyres, pressure and wear the cornering stiffness (p_ky1; in ST mu cancels and the
  # mass enters only through m / I_z, so these two are what changes ST's lateral dynamics).
  plant_cornering_stiffness_scale: [0.7, 1.1]
  # GPS: an RTK fix is good to 1-3 cm (sigma on each coordinate).
  plant_gps_noise_std: [0.0, 0.03]
  # Wheel odometry and IMU: the noise and bias the twist test of issue 19 uses as its bounds.
  plant_speed_noise_std: [0.0, 0.05]  # m/s
  plant_speed_bias: [-0.2, 0.2]  # m/s
  plant_yaw_rate_noise_std: [0.0, 0.01]  # rad/s
  plant_yaw_rate_bias: [-0.02, 0.02]  # rad/s
# CommonRoad models, in turn: sample i is models[i % 2] (ST: linear tyres; MB: the multi-body
# model with Pacejka tyres, roll and wheel spin).
models: [st, mb]
# What the controller is told: its parameter = the plant's true value x a factor uniform in
# told_error, drawn per sample and parameter (a user's estimate, 30 % off at most). All else is
# the vehicle's shipped config/vehicle_N.yaml (geometry, limits, prediction model, estimator).
estimates:
  speed_time_constant: plant_speed_time_constant
  steering_time_constant: plant_steering_time_constant
  delay_compensation: plant_actuation_delay
told_error: [0.7, 1.3]
# The targets of issue 19: CommonRoad vehicles 1-3; lane_change, s_curve and circle at 6-12 m/s
# as the lateral limit allows. With 4 m/s^2 (below) the circle (radius 10 m) allows 6.3 m/s, the
# s_curve (|kappa| <= 0.04 1/m) 10 m/s and the lane_change (0.035 1/m) 10.7 m/s: above that the
# speed profile slows the car in the curves, so the faster rows still differ on the straights.
vehicles: [1, 2, 3]
tracks:
  lane_change: [6, 8, 10, 12]
  s_curve: [6, 8, 10, 12]
  circle: [6]
# Samples per vehicle (--family-size overrides).
size: 30
# Parameters of every run, under --params and the vehicle's YAML: the lateral limit of the
# comparison the baselines were tuned at (config/baselines.yaml) and issue 19's measurements.
params:
  lateral_acceleration_limit: 4.0
