# The source study's own settings: Q = R = 0.01 I, its Table 1 constants, horizon 10
# ("for N < 10"), no terminal weight beyond Q, no rate limits or rate weights.
# The study does not state its step time; 0.1 s is assumed.
# Select its printed (approximate) A(k), B(k) with `model: study` or `--model study`.
/**:
  ros__parameters:
    wheelbase: 2.5
    gps_offset_forward: 1.25
    gps_offset_left: 0.0
    steering_limit: 0.5235987755982988  # 30 deg, the study's steering limit
    speed_limit: 2.0
    steering_rate_limit: 100.0  # the study has none; this is the schema's maximum
    acceleration_limit: 100.0
    horizon_steps: 10
    step_time: 0.1
    state_weights: [0.01, 0.01, 0.01]
    terminal_weights: [0.01, 0.01, 0.01]
    input_weights: [0.01, 0.01]
    input_rate_weights: [0.0, 0.0]
    model: exact
    # The study discretises by forward Euler; an Euler step from the reference state does not
    # land on the next reference state, so the controller "corrects" an error that is not
    # there (about 1 mm on run 2). The exact RK4 map removes that; model: study keeps Euler.
    discretization: rk4
    solver_tolerance: 1.0e-7  # the study's weights are tiny, so the QP needs a tighter tolerance
