# A slalom the SITL's realistic boat can sail: amplitude 5 m over a wavelength of 10 m keeps
# the path within 27 deg of the beam, so no heading enters its no-go zone (~45 deg off the
# wind, 55-60 deg with this sail law). The boat turns five times faster per metre than the
# paper's: the controller's rudder_effectiveness must be calibrated ('slalom calibrate').
name: realistic-slalom
description: A crosswind slalom for the realistic boat model (lift/drag tables, no-go zone).
path:
  kind: sine
  amplitude_m: 5
  wavelength_m: 10
  gain: 0.1
  direction: +x1
gates:
  place: extrema
  width_m: 3
  count: 6
  first_x1_m: 0
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
  rudder_effectiveness: 1.0   # calibrated: what 'slalom calibrate' measures on this boat
start:
  x1_m: -10
  x2_m: -2
  heading_deg: 0
  speed_mps: 1
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 400
