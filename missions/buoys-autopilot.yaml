# The buoys.yaml course planned in the ground station instead of typed here: the buoys are the
# waypoints (NAV_WAYPOINT items) of the mission stored on the autopilot, in sailing order,
# planned and uploaded with QGroundControl, Mission Planner or MAVProxy ('wp load FILE').
# 'slalom run' downloads them before it flies and lays the path through them, every gate
# width_m wide; an autopilot with no stored mission is refused (exit 2) and left as it was.
# The mission frame's origin is the first buoy (+x1 east), the start 15 m behind it.
name: buoys-autopilot
description: The gates are the autopilot's stored waypoints, downloaded by 'slalom run'.
path:
  kind: through_gates
  gain: 0.3                 # [1/m]: off the path the field turns toward it by atan(0.3 e)
  min_turn_radius_m: 2      # 2 / rudder_effectiveness: half the boat's tightest turn
gates:
  source: autopilot         # each NAV_WAYPOINT of the stored mission is a buoy
  width_m: 4
wind:
  speed_mps: 3
  from_compass_deg: 0
boat:
  model: realistic
controller:
  rate_hz: 10
  rudder_effectiveness: 1.0
end:
  after_last_gate: true
  linger_s: 5
  duration_s: 400
