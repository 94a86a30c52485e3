"""The optimal control problems, each composed from the OCP core (``biorob_ocp.ocp``).

A problem lists its schedule of rest-to-rest moves and holds, its own path constraints and its
objective (:class:`biorob_ocp.ocp.Problem`); :func:`biorob_ocp.ocp.solve_problem` does the rest.
"""

from biorob_ocp.problems.backed_off import BackedOff, DriveBackOff, check_spread
from biorob_ocp.problems.base import RestToRestProblem
from biorob_ocp.problems.multi_model import MultiModel
from biorob_ocp.problems.pick_place import PickPlace
from biorob_ocp.problems.point_to_point import PointToPoint
from biorob_ocp.task.definition import Task, TaskKind

PROBLEMS: dict[TaskKind, type[RestToRestProblem]] = {
    TaskKind.PICK_PLACE: PickPlace,
    TaskKind.POINT_TO_POINT: PointToPoint,
}


def problem_for(task: Task) -> RestToRestProblem:
    """The OCP of a task, by its kind."""
    return PROBLEMS[task.kind](task)


__all__ = [
    "PROBLEMS",
    "BackedOff",
    "DriveBackOff",
    "MultiModel",
    "PickPlace",
    "PointToPoint",
    "RestToRestProblem",
    "check_spread",
    "problem_for",
]
