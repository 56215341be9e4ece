# placeholder, replaced by the tuning sweep
pure_pursuit:
  default: {lookahead_time: 1.0, min_lookahead: 3.0, max_lookahead: 20.0}
  vehicle_1: {lookahead_time: 1.0, min_lookahead: 3.0, max_lookahead: 20.0}
  vehicle_2: {lookahead_time: 1.0, min_lookahead: 3.0, max_lookahead: 20.0}
  vehicle_3: {lookahead_time: 1.0, min_lookahead: 3.0, max_lookahead: 20.0}
stanley:
  default: {gain: 1.0, softening: 1.0}
  vehicle_1: {gain: 1.0, softening: 1.0}
  vehicle_2: {gain: 1.0, softening: 1.0}
  vehicle_3: {gain: 1.0, softening: 1.0}
