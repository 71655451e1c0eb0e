"""The edge to an autopilot: telemetry in, actuator commands out, over MAVLink."""
