# Paper §2.1, Figure 1: a Dubins car (speed 1 m/s) attracted by the line x2 = 0.
name: dubins-line
description: The Dubins car of eq. 2 converging to the line x2 = 0 (paper §2.1).
path:
  kind: line
  from: [0, 0]
  to: [100, 0]
  sliding_m: 0           # alpha of the sliding-mode variant; 0 = eq. 6 exactly
boat:
  model: dubins
  speed: 1
controller:
  rate_hz: 10
start:
  x1_m: 0
  x2_m: 8
  heading_deg: 120       # mission frame, counter-clockwise from +x1
end:
  duration_s: 40
