"""The exit status of every ``slalom`` command, in one place (the README's table).

>>> int(EXIT_INPUT), int(EXIT_INTERNAL)
(2, 4)
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["EXIT_INPUT", "EXIT_INTERNAL", "EXIT_LINK", "EXIT_MISSED", "EXIT_OK", "EXIT_PIPE",
           "Exit"]


class Exit(IntEnum):
    """The process's exit codes, one per kind of outcome (the README's table)."""
    OK = 0  # done: the mission flown, the file valid, the record drawn
    MISSED = 1  # the run did not achieve its mission (gates missed)
    INPUT = 2  # bad input: a mission file, an option, a record
    LINK = 3  # a link or autopilot problem: no heartbeat, refused pre-flight, lost, taken over
    INTERNAL = 4  # a bug in slalom-companion: one line, SLALOM_TRACEBACK=1 for the traceback
    # the reader of the output went away (``slalom check X | head -1``): no message, and the
    # status of a Unix tool killed by SIGPIPE (128 + 13), as a shell reports it
    PIPE = 141


EXIT_OK, EXIT_MISSED, EXIT_INPUT, EXIT_LINK, EXIT_INTERNAL, EXIT_PIPE = (
    Exit.OK, Exit.MISSED, Exit.INPUT, Exit.LINK, Exit.INTERNAL, Exit.PIPE)
