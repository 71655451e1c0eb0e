# The paper's slalom sailed toward -x1 with a wind from the south-south-east: the boat reaches
# with the wind on its quarter, never closer than 65 deg to it, not the paper's pure crosswind.
name: slalom-westward
description: The paper's sine slalom sailed westward with a south-south-easterly wind.
path:
  kind: sine
  amplitude_m: 10
  wavelength_m: 10
  gain: 0.1
  direction: -x1
gates:
  place: extrema
  width_m: 3
  count: 6
  first_x1_m: 0
wind:
  speed_mps: 2.5
  from_compass_deg: 160  # from south-south-east (compass, the direction it comes FROM)
boat:
  model: paper
controller:
  rate_hz: 20
start:
  x1_m: 10
  x2_m: 3
  heading_deg: 180       # toward -x1
  speed_mps: 1
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 400
