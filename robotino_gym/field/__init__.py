"""The LLSF 2012 field: layout, geometry queries, path planner and track files."""

from robotino_gym.field.geometry import (
    Boxes,
    Obstacle,
    box_signed_distance,
    segment_box_distance,
    wall_distance,
)
from robotino_gym.field.llsf import (
    APPROACH_DISTANCE,
    MACHINE_SIZE,
    ROBOT_RADIUS,
    Field,
    LLSFField,
    Location,
    Zone,
)
from robotino_gym.field.planner import PlannedPath, Task, plan, random_task, spline_points
from robotino_gym.field.tracks import (
    Track,
    check_track,
    example_tracks,
    load_tracks,
    save_tracks,
    thesis_tracks,
    validation_tracks,
)

__all__ = [
    "APPROACH_DISTANCE",
    "MACHINE_SIZE",
    "ROBOT_RADIUS",
    "Boxes",
    "Field",
    "LLSFField",
    "Location",
    "Obstacle",
    "PlannedPath",
    "Task",
    "Track",
    "Zone",
    "box_signed_distance",
    "check_track",
    "example_tracks",
    "load_tracks",
    "plan",
    "random_task",
    "save_tracks",
    "segment_box_distance",
    "spline_points",
    "thesis_tracks",
    "validation_tracks",
    "wall_distance",
]
