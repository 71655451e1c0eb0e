"""The SITL board's behaviour (ArduPilot/PX4 profile) and its world's physics, without I/O."""
