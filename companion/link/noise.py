"""The bad-frame count of one link: corrupt frames, or junk between frames, said on close.

Only what comes after the first good MAVLink frame counts. Before it a board may write text on
its port: ArduPilot prints its boot messages ("Init Gyro***") on its first serial port, and a
link opened during a boot sees them. That text is not noise on the line, and a report of
"corrupt frames" for it would send a user after a cable that is fine. Once a frame has been
understood, anything that cannot be is counted: a line that really is noisy is still reported.

>>> noise = FrameNoise()
>>> noise.corrupt(); noise.good(); noise.corrupt(2)
>>> noise.bad, noise.before_first
(2, 1)
>>> noise.report("tcp:127.0.0.1:5760")
'2 corrupt frames from tcp:127.0.0.1:5760 were dropped (a noisy link: check the cable or \
the radio)'
"""

from __future__ import annotations

__all__ = ["FrameNoise", "noise_line"]


def noise_line(bad: int, where: str) -> str:
    """What a link says on close of the ``bad`` frames it dropped."""
    return (f"{bad} corrupt frames from {where} were dropped (a noisy link: check the cable or "
            "the radio)")


class FrameNoise:
    """Counts what a link's parser could not use, from the first frame it could on."""

    def __init__(self) -> None:
        self.bad = 0  # corrupt frames or junk after the first good frame
        self.before_first = 0  # what came before it (a board's boot text): not counted as bad
        self.synced = False  # a good frame has come

    def good(self) -> None:
        """A whole, valid frame: from now on whatever cannot be parsed is noise."""
        self.synced = True

    def corrupt(self, count: int = 1) -> None:
        """``count`` corrupt frames or runs of junk."""
        if self.synced:
            self.bad += count
        else:
            self.before_first += count

    def report(self, where: str) -> str | None:
        """The line said on close, or None for a clean link."""
        return noise_line(self.bad, where) if self.bad else None
