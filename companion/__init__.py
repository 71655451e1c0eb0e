"""slalom-companion: tight slalom control for sailboat robots (Le Gallic et al., IRSC 2018).

The core (``fields``, ``law``, ``frames``, ``gates``, ``mission``) is pure math and parsing with
no I/O; the MAVLink link, the loop and the CLI sit at the edges.
"""

__version__ = "0.1.0"
