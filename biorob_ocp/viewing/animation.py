"""The plans in 3-D: one self-contained HTML animation (plotly, its JavaScript embedded).

``animate(folder)`` reads what ``plan``, ``simulate``, ``check``, ``compare`` or ``robustness``
wrote: each ``<method>/trajectory.csv`` (the plan) and, where present, a
``<method>/<scenario>/simulation.csv`` (the closed loop, drawn as a ghost). The arm is the
robot's URDF (:func:`biorob_ocp.robot.urdf.robot_urdf`, parsed by Pinocchio); the table, the targets
and each method's tip path are drawn still, and a timeline with play/pause and a scrubber moves
every method's arm at once (the legend shows or hides a method).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import plotly.graph_objects as go
import plotly.io as pio
from plotly.colors import qualitative

from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import read_trajectory_csv
from biorob_ocp.common.names import Method
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.robot.urdf import robot_urdf
from biorob_ocp.task.definition import Task, task_of
from biorob_ocp.world.scene import Shape, ShapeKind

FRAME_RATE = 25.0  # [frames/s] of the timeline
GHOST_SCENARIO = "nominal"
MESH_SEGMENTS = 24  # around a cylinder or a sphere in the drawing


@dataclass(frozen=True)
class MethodMotion:
    """One method's joint paths: the plan and, if simulated, the closed loop [s, rad]."""

    method: str
    t: np.ndarray
    q: np.ndarray
    ghost_t: np.ndarray | None = None
    ghost_q: np.ndarray | None = None

    @property
    def end(self) -> float:
        return float(max(self.t[-1], self.t[-1] if self.ghost_t is None else self.ghost_t[-1]))


class UrdfArm:
    """Points to draw the arm through (base, joint origins, tip) from its URDF, in the world [m]."""

    def __init__(self, robot: RobotModel):
        self.model = pin.buildModelFromXML(robot_urdf(robot))
        self.data = self.model.createData()
        self.tip = self.model.getFrameId("tip")

    def points(self, q) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        joints = [self.data.oMi[j].translation for j in range(1, self.model.njoints)]
        return np.array([np.zeros(3), *joints, self.data.oMf[self.tip].translation])


def _simulation_columns(path: Path, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, q (simulated) and q_d (the plan) of a ``simulation.csv``."""
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: data[:, i] for i, name in enumerate(header)}
    try:
        return (
            col["t"],
            np.column_stack([col[f"q{i + 1}"] for i in range(n)]),
            np.column_stack([col[f"q_d{i + 1}"] for i in range(n)]),
        )
    except KeyError as exc:
        raise ConfigError(
            str(path), exc.args[0], "column missing", "give a simulation.csv that simulate wrote"
        ) from None


def _ghost(folder: Path) -> Path | None:
    found = sorted(folder.glob("*/simulation.csv"), key=lambda p: (p.parent.name != GHOST_SCENARIO, p.parent.name))
    return found[0] if found else None


def read_motions(folder: Path, n: int) -> list[MethodMotion]:
    """Every method's plan (and simulation) in ``folder``, in the order of :class:`Method`."""
    motions = []
    for method in Method:
        sub = folder / method.value
        plan_file, ghost = sub / "trajectory.csv", _ghost(sub)
        simulated = _simulation_columns(ghost, n) if ghost is not None else None
        if plan_file.is_file():
            planned = read_trajectory_csv(plan_file, n)
            t, q = planned.t, planned.q
        elif simulated is not None:
            t, _, q = simulated  # the simulation's reference is the plan
        else:
            continue
        ghost_t, ghost_q = simulated[:2] if simulated is not None else (None, None)
        motions.append(MethodMotion(method.value, t, q, ghost_t, ghost_q))
    return motions


def _at(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``values`` (K, n) at ``times``, held at the ends."""
    return np.column_stack([np.interp(times, t, values[:, j]) for j in range(values.shape[1])])


def _line(points: np.ndarray, **style) -> dict:
    """A scatter3d trace as plain data (frames are many: plotly's validation is skipped for them)."""
    p = np.round(points, 4)
    return dict(type="scatter3d", x=p[:, 0].tolist(), y=p[:, 1].tolist(), z=p[:, 2].tolist(), **style)


def obstacle_mesh(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """A shape of the cell as a triangle mesh in the base frame: vertices (V, 3) [m], triangles (T, 3)."""
    if shape.kind is ShapeKind.BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.5 * np.array(shape.dims)
        faces = [
            (0, 1, 3),
            (0, 3, 2),
            (4, 6, 7),
            (4, 7, 5),
            (0, 4, 5),
            (0, 5, 1),
            (2, 3, 7),
            (2, 7, 6),
            (0, 2, 6),
            (0, 6, 4),
            (1, 5, 7),
            (1, 7, 3),
        ]
        local, triangles = corners, np.array(faces)
    elif shape.kind is ShapeKind.CYLINDER:
        radius, length, k = shape.dims[0], shape.dims[1], MESH_SEGMENTS
        angle = np.linspace(0, 2 * np.pi, k, endpoint=False)
        ring = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
        local = np.vstack(
            [
                np.column_stack([ring, np.full(k, -length / 2)]),
                np.column_stack([ring, np.full(k, length / 2)]),
                [[0, 0, -length / 2], [0, 0, length / 2]],
            ]
        )
        side = [(i, (i + 1) % k, k + i) for i in range(k)] + [((i + 1) % k, k + (i + 1) % k, k + i) for i in range(k)]
        caps = [(2 * k, (i + 1) % k, i) for i in range(k)] + [(2 * k + 1, k + i, k + (i + 1) % k) for i in range(k)]
        triangles = np.array(side + caps)
    else:
        radius, k = shape.dims[0], MESH_SEGMENTS
        theta, phi = np.meshgrid(np.linspace(0, np.pi, k // 2), np.linspace(0, 2 * np.pi, k, endpoint=False))
        local = radius * np.column_stack(
            [(np.sin(theta) * np.cos(phi)).ravel(), (np.sin(theta) * np.sin(phi)).ravel(), np.cos(theta).ravel()]
        )
        rows = k // 2
        triangles = np.array(
            [
                t
                for a in range(k)
                for b in range(rows - 1)
                for t in (
                    ((a * rows + b), ((a + 1) % k) * rows + b, a * rows + b + 1),
                    (((a + 1) % k) * rows + b, ((a + 1) % k) * rows + b + 1, a * rows + b + 1),
                )
            ]
        )
    return local @ shape.rotation.T + shape.position, triangles


def _obstacle_traces(task: Task) -> list:
    traces = []
    for shape in task.scene.obstacles:
        vertices, triangles = obstacle_mesh(shape)
        v, t = np.round(vertices, 4), triangles
        traces.append(
            go.Mesh3d(
                x=v[:, 0],
                y=v[:, 1],
                z=v[:, 2],
                i=t[:, 0],
                j=t[:, 1],
                k=t[:, 2],
                color="#90a4ae",
                opacity=0.55,
                name=shape.name,
                hovertext=shape.name,
                hoverinfo="text",
                flatshading=True,
            )
        )
    return traces


def _still_traces(task: Task, arm: UrdfArm, motions: list[MethodMotion], colors: list[str]) -> list:
    waypoints = [w for w in task.waypoints.values()]
    span = np.array([w.position for w in waypoints])
    reach = max(0.3, float(np.abs(span[:, :2]).max()) + 0.15)
    grid = np.linspace(-reach, reach, 2)
    height = task.config.table_height
    traces = [
        go.Surface(
            x=grid,
            y=grid,
            z=np.full((2, 2), height),
            showscale=False,
            opacity=0.25,
            colorscale=[[0, "#8d6e63"], [1, "#8d6e63"]],
            name="table",
            hoverinfo="skip",
        )
    ]
    traces += _obstacle_traces(task)
    targets = [w for w in waypoints if w.name in task.targets or w.name in ("home", "start")]
    traces.append(
        _line(
            np.array([w.position for w in targets]),
            mode="markers+text",
            name="targets",
            text=[w.name for w in targets],
            textposition="top center",
            marker=dict(size=5, color="black", symbol="diamond"),
        )
    )
    for motion, color in zip(motions, colors):
        tip = np.array([arm.points(q)[-1] for q in motion.q[:: max(1, len(motion.q) // 400)]])
        traces.append(
            _line(
                tip,
                mode="lines",
                name=f"{motion.method} tip path",
                legendgroup=motion.method,
                showlegend=False,
                line=dict(color=color, width=2),
            )
        )
    return traces


def _moving_traces(
    arm: UrdfArm,
    motions: list[MethodMotion],
    colors: list[str],
    k: int,
    plan_at: list[np.ndarray],
    ghost_at: list[np.ndarray | None],
) -> list:
    traces = []
    for motion, color, planned, ghost in zip(motions, colors, plan_at, ghost_at):
        traces.append(
            _line(
                arm.points(planned[k]),
                mode="lines+markers",
                name=motion.method,
                legendgroup=motion.method,
                line=dict(color=color, width=9),
                marker=dict(size=4, color=color),
            )
        )
        if ghost is not None:
            traces.append(
                _line(
                    arm.points(ghost[k]),
                    mode="lines",
                    name=f"{motion.method} simulated",
                    legendgroup=motion.method,
                    showlegend=False,
                    opacity=0.35,
                    line=dict(color=color, width=14),
                )
            )
    return traces


def animation_figure(task: Task, motions: list[MethodMotion]) -> dict:
    """The plotly figure (as a dict): still scene, one animated arm (and ghost) per method, a
    timeline. The still part and the layout are validated by plotly, the frames are plain data."""
    arm = UrdfArm(task.robot)
    colors = [qualitative.Plotly[i % len(qualitative.Plotly)] for i in range(len(motions))]
    end = max(m.end for m in motions)
    times = np.arange(0.0, end + 0.5 / FRAME_RATE, 1.0 / FRAME_RATE)
    plan_at = [_at(m.t, m.q, times) for m in motions]
    ghost_at = [None if m.ghost_q is None else _at(m.ghost_t, m.ghost_q, times) for m in motions]
    still = _still_traces(task, arm, motions, colors)
    first = _moving_traces(arm, motions, colors, 0, plan_at, ghost_at)
    moving = list(range(len(still), len(still) + len(first)))
    frames = [
        dict(name=f"{t:.2f}", traces=moving, data=_moving_traces(arm, motions, colors, k, plan_at, ghost_at))
        for k, t in enumerate(times)
    ]
    step = dict(frame=dict(duration=1000 / FRAME_RATE, redraw=True), transition=dict(duration=0), mode="immediate")
    fig = go.Figure(data=still + first)
    fig.update_layout(
        title=f"{task.robot.name}: {task.path.name} ({', '.join(m.method for m in motions)})",
        scene=dict(
            aspectmode="data",
            xaxis_title="x [m]",
            yaxis_title="y [m]",
            zaxis_title="z [m]",
            camera=dict(eye=dict(x=1.4, y=-1.6, z=0.9)),
        ),
        legend=dict(title="method (click to hide)"),
        height=720,
        margin=dict(l=0, r=0, t=50, b=0),
        updatemenus=[
            dict(
                type="buttons",
                x=0.02,
                y=0.02,
                xanchor="left",
                yanchor="bottom",
                direction="left",
                buttons=[
                    dict(label="play", method="animate", args=[None, {**step, "fromcurrent": True}]),
                    dict(
                        label="pause",
                        method="animate",
                        args=[[None], {**step, "frame": {"duration": 0, "redraw": False}}],
                    ),
                ],
            )
        ],
        sliders=[
            dict(
                active=0,
                x=0.15,
                len=0.83,
                y=0.02,
                yanchor="bottom",
                currentvalue=dict(prefix="t = ", suffix=" s"),
                steps=[dict(label=f["name"], method="animate", args=[[f["name"]], step]) for f in frames],
            )
        ],
    )
    return {**fig.to_plotly_json(), "frames": frames}


def animate(folder: str | Path, task_file: str | Path | None = None) -> dict:
    """The animation of the runs in ``folder``.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the folder holds no plan, or its task cannot be found.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(str(folder), "<folder>", "no such folder", "give the --out folder of plan, check or compare")
    no_plan = ConfigError(
        str(folder),
        "<folder>",
        "no plan in it (no <method>/trajectory.csv or simulation.csv)",
        "give the --out folder of plan, simulate, check or compare",
    )
    if not any(folder.glob("*/trajectory.csv")) and not any(folder.glob("*/*/simulation.csv")):
        raise no_plan
    task = task_of(folder, task_file)
    motions = read_motions(folder, task.robot.n)
    if not motions:
        raise no_plan
    return animation_figure(task, motions)


def figure_html(figure: dict, full_html: bool = True) -> str:
    """The figure as HTML with plotly's JavaScript embedded: opens offline, no CDN."""
    return pio.to_html(
        figure, validate=False, include_plotlyjs=True, full_html=full_html, auto_play=False, div_id="animation"
    )
