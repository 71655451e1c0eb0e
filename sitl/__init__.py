"""The built-in SITL boat: a board that speaks MAVLink like ArduPilot Rover or PX4.

:mod:`sitl.vehicle` is the autopilot's behaviour and the physics, without I/O; :mod:`sitl.net`
serves it over UDP/TCP; :mod:`sitl.cli` is ``slalom sitl`` (also ``python -m sitl``). It uses
the companion's core and boat models; the companion never imports it.
"""
