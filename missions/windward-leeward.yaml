# A windward-leeward of two laps, as a race committee sets one: the start line, a windward mark
# 120 m dead upwind left to port, a leeward gate beside the start, twice round; the finish is
# the leeward gate of the last lap. The path goes round the mark at its clearance and, from the
# leeward gate back to the start line (which it crosses upwind again), round behind the line.
# The boat starts wherever it is: 'slalom run' lays the approach from there (here, for 'slalom
# sim' and 'slalom demo', 15 m behind the start line).
name: windward-leeward
description: Two laps of start line, windward mark (port) and leeward gate, for the realistic boat.
path:
  kind: through_gates
  laps: 2
origin:                     # the start line's centre; +x1 east
  latitude_deg: 48.3904
  longitude_deg: -4.48583
gates:
  - {center: [0, 0], width_m: 6}                     # the start line, crossed upwind
  - {center: [0, 120], round: port, clearance_m: 6}  # the windward mark
  - {center: [-25, 20], width_m: 6}                  # the leeward gate, crossed downwind
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
start:
  x1_m: 0
  x2_m: -15
  heading_deg: 90
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 1500
