# Search space of `mpc-tracker tune`: each entry is one Optuna parameter that sets a controller
# parameter (or some elements of a list parameter). low/high bound it; log: true samples on a
# log scale; type: int for integers. The defaults of config/params.yaml and config/vehicle_N.yaml
# lie inside every range (the first trial is the parameters as given).
search:
  - {name: position_weight, parameter: state_weights, elements: [0, 1], low: 1.0, high: 300.0, log: true}
  - {name: heading_weight, parameter: state_weights, elements: [2], low: 1.0, high: 300.0, log: true}
  - {name: terminal_position_weight, parameter: terminal_weights, elements: [0, 1], low: 10.0, high: 3000.0, log: true}
  - {name: terminal_heading_weight, parameter: terminal_weights, elements: [2], low: 10.0, high: 3000.0, log: true}
  - {name: speed_rate_weight, parameter: input_rate_weights, elements: [0], low: 0.01, high: 10.0, log: true}
  - {name: steering_rate_weight, parameter: input_rate_weights, elements: [1], low: 0.01, high: 100.0, log: true}
  - {name: horizon_steps, parameter: horizon_steps, low: 8, high: 40, type: int}
  - {name: measurement_filter_time, parameter: measurement_filter_time, low: 0.0, high: 1.5}
  # Per (m/s^3)^2 of lateral jerk: the car files ship 5e-5, the study's params.yaml 0.
  - {name: lateral_jerk_weight, parameter: lateral_jerk_weight, low: 0.0, high: 5.0e-4}
