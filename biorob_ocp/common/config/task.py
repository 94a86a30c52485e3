"""The task config schema: a pick and place (``home``, ``pick``, ``place``) or a point-to-point
joint move (``move``), and the settings of every method."""

from __future__ import annotations

from pydantic import Field, model_validator

from biorob_ocp.common.config.base import FieldProblem, NonNegative, Positive, Real, Strict
from biorob_ocp.common.config.planning import (
    FilteredCubicSettings,
    JointLimitSettings,
    OptimalSettings,
    PathSettings,
    RetimingSettings,
    SpeedRule,
)
from biorob_ocp.common.config.robot import Length
from biorob_ocp.common.config.safety import SafetySettings
from biorob_ocp.common.config.scene import Obstacle, PayloadShape, PlanningSettings
from biorob_ocp.common.config.simulation import ScenarioConfig, SimulationSettings, UncertaintySet, VerificationSettings


class Pose(Strict):
    """Gripper tip position [m] (base frame) and pitch [rad] (x-axis above the horizontal)."""

    position: tuple[Length, Length, Length]  # [m] the tip's target in the base frame
    pitch: Real = Field(default=-1.5707963267948966, description="-pi/2: pointing straight down")


class Dwell(Strict):
    """Rest at pick and place [s]; the payload weight is taken up or released during it."""

    pick: Positive = 0.6  # [s] rest at pick while the gripper closes
    place: Positive = 0.6  # [s] rest at place while the gripper opens


class JointMove(Strict):
    """A point-to-point move between two joint configurations [rad], rest to rest."""

    start: list[Real]  # [rad] joint angles at the start
    goal: list[Real]  # [rad] joint angles at the goal


PICK_PLACE_FIELDS = ("home", "pick", "place")


class TaskConfig(Strict):
    """A pick and place (``home``, ``pick``, ``place``) or a point-to-point ``move``: one of them."""

    robot: str = Field(description="robot config, relative to the task file")
    payload_kg: NonNegative = 0.5  # [kg] the carried object's mass
    table_height: Real | None = Field(None, description="z of the table surface [m]; pick and place: 0 if not given")
    home: list[Real] | None = None  # [rad] joint angles where the task starts and ends
    pick: Pose | None = None  # where the object is picked
    place: Pose | None = None  # where it is placed
    move: JointMove | None = None  # a point-to-point joint move instead of home/pick/place
    approach_height: Positive = 0.10  # [m] height of the straight vertical approach above pick and place
    dwell: Dwell = Dwell()  # rests at pick and place
    speed_rule: SpeedRule = SpeedRule()  # the default time stamps of the segments
    path: PathSettings = PathSettings()  # how the path is sampled for IK
    sample_time: Positive = Field(0.001, description="trajectory sample time [s]")
    filtered_cubic: FilteredCubicSettings = FilteredCubicSettings()  # the paper's baseline (filtered-cubic)
    limits: JointLimitSettings = JointLimitSettings()  # joint limits for ruckig, toppra and shaped
    retiming: RetimingSettings = RetimingSettings()  # smoothing of the ruckig and toppra results
    optimal: OptimalSettings = OptimalSettings()  # the OCP (optimal, robust)
    simulation: SimulationSettings = SimulationSettings()  # the closed-loop simulation and its controller
    verification: VerificationSettings = VerificationSettings()  # what check holds the simulated run to
    scenarios: dict[str, ScenarioConfig] = Field(default_factory=dict, description="extra named scenarios")
    uncertainty: UncertaintySet = Field(UncertaintySet(), description="robustness: where the real plant may lie")
    scene: list[Obstacle] | str = Field(
        default_factory=list, description="obstacles, or a file: a YAML list of them or a URDF of the cell"
    )
    payload_shape: PayloadShape | None = None  # the carried object's shape at the tip; default: none
    planning: PlanningSettings = PlanningSettings()  # collision-free paths of the free segments
    safety: SafetySettings = SafetySettings()  # contact with people: regions, points, collision reaction

    @model_validator(mode="after")
    def _one_kind_of_task(self):
        given = [name for name in PICK_PLACE_FIELDS if getattr(self, name) is not None]
        if self.move is not None and given:
            raise FieldProblem(
                "move",
                f"a task has either 'move' or {'/'.join(PICK_PLACE_FIELDS)}, not both "
                f"(found {', '.join(given)}); remove one of them",
            )
        if self.move is None and len(given) < len(PICK_PLACE_FIELDS):
            missing = [name for name in PICK_PLACE_FIELDS if name not in given]
            raise FieldProblem(
                missing[0] if given else "move",
                "a task needs either 'move' (a point-to-point "
                f"joint move) or {', '.join(PICK_PLACE_FIELDS)}; add "
                f"{'it' if given else 'move: {start: [...], goal: [...]}'}",
            )
        return self

    @model_validator(mode="after")
    def _pick_is_not_place(self):
        if self.pick is not None and self.place is not None and self.pick.position == self.place.position:
            raise FieldProblem(
                "place.position", "equals pick.position: there is nothing to carry; move it away from the pick"
            )
        return self

    @property
    def is_point_to_point(self) -> bool:
        return self.move is not None

    @property
    def table(self) -> float | None:
        """The table height [m], if the task has a table (a pick and place always has, at 0 by default)."""
        return self.table_height if self.table_height is not None or self.is_point_to_point else 0.0
