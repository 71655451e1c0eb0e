"""A plan file's buoys as a mission's course: which of them are marks (``marks:`` names them
by the number the ground station shows), the laps its DO_JUMP makes, and what ``slalom check``
lists of the file. The loader's ``gates: {source: plan}`` calls :func:`plan_course`; every
step is one pass over the items.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

from companion.mission.model import CourseSpec
from companion.mission.plan_items import Plan, item_ranges

__all__ = ["numbered", "plan_course"]


def numbered(label: Callable[[int], str], sides: Sequence[int | None]) -> Callable[[int], str]:
    """How a message names course item ``i``: where it comes from, then its number on the
    course from 1 and what it is ('gates[0] (gate 1)', 'course.plan item 74 (mark 3)').

    >>> numbered(lambda i: f"gates[{i}]", [None, 1])(1)
    'gates[1] (mark 2)'
    """
    return lambda i: f"{label(i)} ({'gate' if sides[i] is None else 'mark'} {i + 1})"


def plan_course(plan: Plan, spec: CourseSpec, marks: Mapping[int, int],
                error: Callable[[str, str], Exception]
                ) -> tuple[CourseSpec, list[int | None]]:
    """``spec`` with the plan's laps, its buoys' labels and the listing of the file, and each
    buoy's side (None: a gate). ``marks`` (item number -> side) may name a buoy, or an item
    that is one passage with a buoy (the buoy is the mark); ``error(key, message)`` makes the
    refusal (a mark naming no buoy, laps given twice)."""
    index = {w.item: i for i, w in enumerate(plan)}
    for s in plan.skipped:
        if s.buoy is not None:
            index[s.item] = index[s.buoy]
    sides: list[int | None] = [None] * len(plan)
    for number, side in marks.items():
        if number not in index:
            raise error("marks", f"names item {number}, which is not a buoy of {plan.name} "
                                 f"(its buoys are {item_ranges((w.item for w in plan), 40)})")
        i = index[number]
        if sides[i] not in (None, side):
            raise error("marks", f"names item {number} and item {plan[i].item}, one passage "
                                 f"of the course, with two sides")
        sides[i] = side
    if plan.laps > 1 and spec.laps > 1:
        raise error("file", f"{plan.name} makes {plan.laps} laps with a DO_JUMP, and "
                            f"path.laps gives {spec.laps}: give the laps in one place")
    listing = tuple((e.depth, e.buoy, e.text) for e in plan.listing())
    spec = replace(spec, laps=max(spec.laps, plan.laps), notes=plan.notes(), listing=listing,
                   labels=tuple(plan.label(i) for i in range(len(plan))))
    return spec, sides
