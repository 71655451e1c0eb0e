"""slalom-companion: tight slalom control for sailboat robots (Le Gallic et al., IRSC 2018).

The layers, each importing only those below it (``tests/test_layers.py`` enforces it):

* :mod:`companion.core`: pure math (frames, fields, the law, gates, metrics, feasibility,
  WGS84 <-> mission frame); no I/O, no MAVLink, no RC channel;
* :mod:`companion.mission`: what a mission is and how a YAML file says it; the shipped missions;
* :mod:`companion.sim`: boat models and the offline simulator (used by ``slalom sim`` and the
  SITL alike);
* :mod:`companion.link`: the edge to an autopilot: telemetry, actuator mapping, MAVLink links;
* :mod:`companion.app`: the loop, calibration, records, plots and the ``slalom`` command.

:mod:`companion.argtypes` is the command-line argument types both CLIs share. The SITL boat
(package ``sitl``) uses the core and the models; nothing here imports it.
"""

__version__ = "0.2.0"
