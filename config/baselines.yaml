# Tuned baseline gains, per vehicle: the best mean cross-track RMS of the sweep in
# mpc_tracker/sim/tuning.py (python -m mpc_tracker.sim.tuning). vehicle_N: CommonRoad vehicle N on
# the ST plant, GPS noise 0.02 m, actuation delay 0.1 s, lateral acceleration limit 4 m/s^2,
# lane_change, s_curve and circle at 4, 8, 12 m/s. default: the parameters as given (the study's
# robot) on the kinematic plant, same noise and delay, lateral limit 2 m/s^2, 1, 3, 5 m/s.
# Grids of vehicle_N and default: pure pursuit lookahead_time 0.25, 0.5, 1 s x min_lookahead
# 1.5, 3, 5, 8 m (max 20 m); Stanley gain 0.5, 1, 2, 4, 8 1/s x softening 0.5, 2 m/s. Read by
# `mpc-tracker compare`.
# family_vehicle_N: one set per vehicle for the whole plant family (config/plant_family.yaml,
# compare --plant-family), the best mean RMS of the grids (with lookahead_time 1.5 s and Stanley
# gain 0.25 1/s added: the first sweep's best sat on the grid's edge) over the family's samples
# 0-1 of vehicle N at sampling seed 1 (compare measures at seed 0), on every track and speed of
# the family (lane_change and s_curve at 6, 8, 10, 12 m/s, circle at 6), a run that misses its
# goal scored 1 m: python -m mpc_tracker.sim.tuning --family config/plant_family.yaml
# --family-size 2 --seed 1 --vehicles N --out DIR (the sets before: 8 m/s alone; docs/plant_family.md).
pure_pursuit:
  default: {lookahead_time: 0.25, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0087 m
  vehicle_1: {lookahead_time: 0.5, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0183 m
  vehicle_2: {lookahead_time: 0.5, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0190 m
  vehicle_3: {lookahead_time: 0.5, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0189 m
  family_vehicle_1: {lookahead_time: 1.0, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0590 m
  family_vehicle_2: {lookahead_time: 0.5, max_lookahead: 20, min_lookahead: 3}  # mean rms 0.0175 m
  family_vehicle_3: {lookahead_time: 0.5, max_lookahead: 20, min_lookahead: 5}  # mean rms 0.0391 m
stanley:
  default: {gain: 4, softening: 2}  # mean rms 0.0063 m
  vehicle_1: {gain: 2, softening: 0.5}  # mean rms 0.0335 m
  vehicle_2: {gain: 2, softening: 0.5}  # mean rms 0.0360 m
  vehicle_3: {gain: 2, softening: 0.5}  # mean rms 0.0350 m
  family_vehicle_1: {gain: 0.5, softening: 0.5}  # mean rms 0.0839 m
  family_vehicle_2: {gain: 2, softening: 0.5}  # mean rms 0.0378 m
  family_vehicle_3: {gain: 1, softening: 0.5}  # mean rms 0.0722 m
