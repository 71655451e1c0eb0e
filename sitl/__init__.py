"""Boat models, the offline simulator and the built-in MAVLink SITL boat."""
