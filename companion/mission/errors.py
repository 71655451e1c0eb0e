"""The error of a course and of the files it is read from, in a module of its own so that
:mod:`~companion.mission.course` and :mod:`~companion.mission.plan_files` both raise it
without importing each other."""

from __future__ import annotations

__all__ = ["CourseError"]


class CourseError(ValueError):
    """One problem with a course: ``index`` is the gate it is about (None: the whole list)."""

    def __init__(self, index: int | None, message: str):
        self.index, self.message = index, message
        super().__init__(message)
