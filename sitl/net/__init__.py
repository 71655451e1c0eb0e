"""The SITL's MAVLink transport: UDP/TCP endpoints, several clients, faults, lockstep."""
