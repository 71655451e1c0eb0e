"""The pure core: math and conventions, no I/O, no MAVLink, no RC channel."""
