# The slalom of Le Gallic et al. (IRSC 2018), §3 and Figure 4: the path x2 = 10 sin(x1 / 10),
# the field edot = -0.1 e, the simplified sailboat of eq. 20, wind blowing toward -x2.
name: paper-slalom
description: The paper's tight slalom through gates at every crest and trough of the sine.
path:
  kind: sine
  amplitude_m: 10        # A
  wavelength_m: 10       # L: x2 = A sin(x1 / L)
  gain: 0.1              # k [1/s]: edot = -k e
  direction: +x1
gates:
  place: extrema         # one gate at every crest and trough
  width_m: 3
  count: 8
  first_x1_m: 0
wind:
  speed_mps: 2
  from_compass_deg: 0    # from the north: blowing toward -x2 (x1 east, x2 north)
boat:
  model: paper
  rho1: 0.003
  rho2: 0.2
  rho3: 3
controller:
  rate_hz: 10
  anticipation: true
  rudder_effectiveness: 0.2   # rho2 of the boat the law is tuned for
  speed_floor_mps: 0.5
  sail_exponent: 1
start:
  x1_m: -10
  x2_m: -5
  heading_deg: 0         # mission frame, counter-clockwise from +x1
  speed_mps: 1
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 400
simulation:
  step_s: 0.05
  seed: 0
