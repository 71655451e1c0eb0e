# A figure-eight whose legs cross at the origin, through the start line twice (it is the finish
# line too): the right lobe clockwise, the left counter-clockwise, on the lemniscate
# x1 = 40 sin t, x2 = 12.5 sin 2t. At the crossing the two legs pass 0 m apart; the guidance
# keeps to the leg between the last gate passed and the next.
name: figure-eight
description: A figure-eight through eight gates, its legs crossing, the start line passed twice.
path:
  kind: through_gates
origin:
  latitude_deg: 48.3904
  longitude_deg: -4.48583
gates:
  - {center: [-15.31, -8.84], width_m: 5}   # the start line
  - {center: [28.28, 12.5], width_m: 5}
  - {center: [40, 0], width_m: 5}
  - {center: [28.28, -12.5], width_m: 5}
  - {center: [-28.28, 12.5], width_m: 5}
  - {center: [-40, 0], width_m: 5}
  - {center: [-28.28, -12.5], width_m: 5}
  - {center: [-15.31, -8.84], width_m: 5}   # the start line again: the finish
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 900
