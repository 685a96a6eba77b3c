"""How long things take in wind: ground speed, legs, and the paths and durations of tasks.

This is the TIME_{k,i,j} of the model (mission-model.md, section 6): the time for drone k to fly
from the point where task i ends to the point where task j starts, at its ground speed on that
leg, plus the duration of task j for drone k. A task's duration is the time to fly its path (the
figure-eight, the drop approach, the survey lawnmower, the climb, the glide), unless the mission
gives it explicitly.

A fixed-wing cannot turn on the spot: a task ends with a course (the drop's heading into the wind,
the last sweep's) and the next one starts with one. A leg is therefore the shortest path of the
kind turn - straight - turn (a CSC Dubins path on the ground, the turns at the drone's turn radius
in this wind), flown at the ground speed of each of its courses; it is a straight line when
neither end has a course (point tasks, the mTSP mapping). A drone with a carrot (Paparazzi's
``CARROT``) is timed as Paparazzi's navigation flies: its gos end when approaching their waypoint
(:func:`~.legs.go_one`, :func:`~.legs.route_one`), its eight and survey as Paparazzi's routines fly
them; the simulator's ``nav="model"`` flies the planner's own paths for a drone without one.

Layers, each using only the ones above it: :mod:`.legs` (ground speed, the time along lines, arcs
and legs, for arrays and for single values), :mod:`.paths` (the segments of tasks and legs),
:mod:`.table` (the time table of a problem, for the solvers) and :mod:`.schedule` (one drone's
route, phase by phase). Import from ``patrol.agents.timing``, not from the modules.
"""

from .legs import QUADRATURE, dubins, dubins_one, ground_speed, leg_duration, leg_time, turn_radius
from .paths import (DROP_APPROACH, DROP_CLIMBOUT, SWEEP_SLACK, Approach, Arc, Drop, Eight, Line, Segment, Survey,
                    TaskPath, drop_of, eight_axis, eight_of, flown_duration, flown_exit, flown_task, into_wind,
                    landing_path, leg_into, leg_path, leg_path_into, survey_of, takeoff_path, task_path)
from .schedule import PhaseKind, PlannedPhase, Start, finish_time, schedule
from .table import TaskEnds, TimeTable, leg_times, task_ends, time_table

__all__ = [
    "QUADRATURE", "dubins", "dubins_one", "ground_speed", "leg_duration", "leg_time", "turn_radius",
    "DROP_APPROACH", "DROP_CLIMBOUT", "SWEEP_SLACK", "Approach", "Arc", "Drop", "Eight", "Line", "Segment", "Survey",
    "TaskPath", "drop_of", "eight_axis", "eight_of", "flown_duration", "flown_exit", "flown_task", "into_wind",
    "landing_path", "leg_into", "leg_path", "leg_path_into", "survey_of", "takeoff_path", "task_path",
    "PhaseKind", "PlannedPhase", "Start", "finish_time", "schedule",
    "TaskEnds", "TimeTable", "leg_times", "task_ends", "time_table",
]
