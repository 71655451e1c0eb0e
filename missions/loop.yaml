# Six gates round a circle of 40 m, sailed counter-clockwise: the course comes back past where
# it began, its lead-out (the ray past the last gate) running beside the lead-in. The start is
# beside the lead-out, where following the nearest point of the whole course would send the
# boat down the lead-out for ever; the guidance follows the part between the last gate passed
# and the next.
name: loop
description: A loop of six gates, started beside its lead-out, for the realistic boat.
path:
  kind: through_gates
origin:
  latitude_deg: 48.3904
  longitude_deg: -4.48583
gates:
  - {center: [40, 0], width_m: 5}
  - {center: [20, 34.64], width_m: 5}
  - {center: [-20, 34.64], width_m: 5}
  - {center: [-40, 0], width_m: 5}
  - {center: [-20, -34.64], width_m: 5}
  - {center: [20, -34.64], width_m: 5}
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
start:                      # beside the lead-out, 4 m off it
  x1_m: 45
  x2_m: -38
  heading_deg: 0
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 900
