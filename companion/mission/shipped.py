"""The missions that ship with the package (the ``missions/`` folder of the checkout, installed
as package data), found by name.

>>> "paper-slalom" in shipped_missions()
True
>>> find_shipped("paper-slalom.yaml").name
'paper-slalom.yaml'
>>> find_shipped("no-such-mission") is None
True
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["DEMO_MISSION", "find_shipped", "shipped_missions"]

DEMO_MISSION = "paper-slalom"  # the README's main job


def shipped_missions() -> dict[str, Traversable]:
    """Name (the file's stem) -> the shipped file, sorted by name."""
    found = {f.name.removesuffix(".yaml"): f for f in files("companion.mission.files").iterdir()
             if f.name.endswith(".yaml") and f.is_file()}
    return dict(sorted(found.items()))


def find_shipped(name: str) -> Traversable | None:
    """The shipped mission called ``name`` (with or without ``.yaml``), or None."""
    if "/" in name or "\\" in name:
        return None  # a path, not a name
    return shipped_missions().get(name.removesuffix(".yaml"))
