# Six buoys laid in Brest harbour and located by GPS: a slalom that is not a sine. The legs are
# 10-13 m long and the buoys stand 1.5-2.5 m either side of the course, laid across a northerly
# wind, so the path through them never heads closer than about 58 deg to the wind (the
# realistic boat's no-go zone is ~45 deg). The mission frame's origin is the first buoy (+x1
# east) and the start is on the lead-in, 15 m behind it: neither is given here.
name: buoys
description: Six GPS buoys, irregular spacing and side offsets, for the realistic boat.
path:
  kind: through_gates
  gain: 0.3                 # [1/m]: off the path the field turns toward it by atan(0.3 e)
  min_turn_radius_m: 2      # 2 / rudder_effectiveness: half the boat's tightest turn
gates:                      # in sailing order; each crossed along the course there
  - {latitude_deg: 48.3904000, longitude_deg: -4.4858300, width_m: 3}
  - {latitude_deg: 48.3903775, longitude_deg: -4.4856814, width_m: 3}
  - {latitude_deg: 48.3904135, longitude_deg: -4.4855194, width_m: 3}
  - {latitude_deg: 48.3903775, longitude_deg: -4.4853844, width_m: 3}
  - {latitude_deg: 48.3904180, longitude_deg: -4.4852088, width_m: 3}
  - {latitude_deg: 48.3903865, longitude_deg: -4.4850738, width_m: 3}
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
  rudder_effectiveness: 1.0   # calibrated: what 'slalom calibrate' measures on this boat
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 400
