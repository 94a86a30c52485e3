"""The task: a config's waypoints turned into joint waypoints by IK, and the path's segments."""

from .definition import Segment, SegmentKind, Task, TaskKind, Waypoint, load_task

__all__ = ["Segment", "SegmentKind", "Task", "TaskKind", "Waypoint", "load_task"]
