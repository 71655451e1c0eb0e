# Paper §2.3, Figure 3: a Dubins car following the limit cycle of the Van der Pol field
# psi(p) = (p2, -(0.01 p1^2 - 1) p2 - p1).
name: van-der-pol
description: The Dubins car on the Van der Pol limit cycle (paper §2.3).
path:
  kind: van_der_pol
  mu: 0.01
boat:
  model: dubins
  speed: 1
controller:
  rate_hz: 10
start:
  x1_m: 5
  x2_m: 5
  heading_deg: 0
end:
  duration_s: 300
