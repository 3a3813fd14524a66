"""The built-in scenarios, all on the paper's grid (160 x 160 cells of 0.15 m) with its two sensors.

The robot stands still at cell (80, 30), facing +x (to the right in the pictures), in a 21 m room
with furniture. Its laser (Hokuyo UTM-30LX: 270 deg, 0.25 deg steps, a plane 0.3 m high, the rear
left 100-135 deg masked by the mast) and its RGB-D camera (Orbbec Astra as a virtual scan: 60 deg,
0.5-8 m, 50 deg vertical field of view, 0.45 m high) share the robot's position.

* ``paper``: Fig. 2 of the paper. A person carrying a panel above the laser's plane walks into the
  camera's view and stops at its left edge (step ``t``); at ``t+1`` she lowers the panel, which
  swings left onto a new cell; after a pause she walks away dragging it.
* ``crossing``: five people cross both fields of view at different distances and speeds.
* ``door``: a sliding door opens and a cart is pushed away (recently free cells), then a person
  walks in through the door.
* ``random``: seeded random walkers in front of the robot, with range noise and dropouts.
* ``classes``: the frame ``{free, human, robot, other}``. Two people cross both views, a
  robot (a 0.5 m disc, 0.6 m tall) crosses them, a person pushes a cart (class "other") across,
  and a fourth walks in towards the robot and stays. The laser reports only occupied (the union
  of the three obstacle classes); the camera classifies what it sees with
  :data:`~evgrid.sim.classifier.DEFAULT_CONFUSION`.
"""

from __future__ import annotations

import math

import numpy as np

from evgrid.belief import Frame
from evgrid.errors import ParameterError
from evgrid.grid import GridGeometry
from evgrid.sim.classifier import Classifier
from evgrid.sim.rangefinder import laser, rgbd_camera
from evgrid.sim.run import Scenario
from evgrid.sim.scene import Agent, Scene, StaticObject, Track, box, circle, rectangle

__all__ = ["CLASS_FRAME", "PAPER_GEOMETRY", "SCENARIOS", "scenario"]

#: The paper's grid: 160 x 160 cells of 0.15 m (Section V-A).
PAPER_GEOMETRY = GridGeometry(resolution=0.15, shape=(160, 160))
_RES = PAPER_GEOMETRY.resolution
#: The robot's cell (row, col); the sensors sit at its centre.
ROBOT_CELL = (80, 30)
_ROBOT_XY = ((ROBOT_CELL[1] + 0.5) * _RES, (ROBOT_CELL[0] + 0.5) * _RES)

SCENARIOS = ("paper", "crossing", "door", "random", "classes")

#: The frame of the ``classes`` scenario.
CLASS_FRAME = Frame(("free", "human", "robot", "other"))


def _cells(r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
    """Box covering cells rows r0..r1-1, cols c0..c1-1."""
    return box(c0 * _RES, r0 * _RES, c1 * _RES, r1 * _RES)


def _centre(row: float, col: float) -> tuple[float, float]:
    """World (x, y) of (fractional) cell centre ``(row, col)``."""
    return (col + 0.5) * _RES, (row + 0.5) * _RES


def _room() -> list[StaticObject]:
    walls = [
        StaticObject(_cells(10, 8, 11, 151), (0.0, 2.5), "wall south"),
        StaticObject(_cells(149, 8, 150, 151), (0.0, 2.5), "wall north"),
        StaticObject(_cells(10, 8, 150, 9), (0.0, 2.5), "wall west"),
        StaticObject(_cells(10, 150, 150, 151), (0.0, 2.5), "wall east"),
    ]
    furniture = [
        StaticObject(box(10.5, 9.0, 11.1, 10.5), (0.0, 2.0), "shelf"),
        # Only its top: the laser passes under it, the camera sees it (a permanent disagreement).
        StaticObject(box(11.4, 13.2, 12.6, 14.1), (0.70, 0.76), "table top"),
        StaticObject(box(3.0, 15.0, 3.6, 16.2), (0.0, 1.0), "cabinet"),
        StaticObject(box(13.5, 6.0, 13.8, 6.3), (0.0, 2.5), "pillar"),
        StaticObject(box(15.0, 17.0, 17.4, 18.2), (0.0, 0.76), "desk"),
        StaticObject(box(2.0, 4.0, 4.4, 5.0), (0.0, 0.76), "desk 2"),
    ]
    return walls + furniture


def _sensors(*, noise: bool = False):
    pose = (*_ROBOT_XY, 0.0)
    if noise:
        return (
            laser(pose, range_noise=0.01, dropout=0.01),
            rgbd_camera(pose, range_noise=0.03, dropout=0.03),
        )
    return laser(pose), rgbd_camera(pose)


def _person(
    track: Track, *, radius: float = 0.22, name: str = "person", kind: str = "human"
) -> Agent:
    return Agent(circle(radius), (0.0, 1.75), track, kind=kind, name=name)


def _paper(rng: np.random.Generator) -> Scenario:
    dt = 0.2
    r0, c0 = ROBOT_CELL
    t = 24  # Fig. 2 (a)-(b); t + 1 is Fig. 2 (c)-(d)
    walk_from = r0 - 14  # outside the camera's view, to the robot's right
    person_row, person_col = r0 + 10, c0 + 20  # cell 1, at the left edge of the camera's view
    steps = np.arange(40)
    times = steps * dt
    # The person: one cell wide, walks +y (leftwards across the view) at 0.75 m/s, stops at cell 1
    # at step t, pauses, then walks away (+x) from step 32.
    rows = np.where(steps <= t, walk_from + steps, person_row).astype(float)
    cols = np.where(steps <= 31, person_col, person_col + (steps - 31)).astype(float)
    person_xy = np.array([_centre(r, c) for r, c in zip(rows, cols)])
    person = Agent(
        circle(0.1),
        (0.0, 1.75),
        Track(times, np.column_stack((person_xy, np.full(len(steps), math.pi / 2)))),
        kind="human",
        name="person",
    )
    # The panel: 0.3 m long, carried 0.8 m up on the person's trailing side (cells 2 and 3 at t);
    # at t + 1 lowered to the floor and swung left (towards the robot): cells 3 and 4.
    panel_keys: list[tuple[float, float, float, float]] = []
    for k in steps:
        if k <= t:
            x, y = _centre(rows[k] - 1.5, person_col)
            panel_keys.append((x, y, math.pi / 2, 0.8))
        else:
            x, y = _centre(person_row - 1.5, person_col - 0.5)
            panel_keys.append((x + (cols[k] - person_col) * _RES, y, 3 * math.pi / 4, 0.0))
    panel_pose = np.array(panel_keys)
    panel = Agent(
        rectangle(0.3, 0.06),
        (0.0, 0.5),
        Track(times, panel_pose[:, :3], panel_pose[:, 3]),
        kind="other",
        name="panel",
    )
    scene = Scene(PAPER_GEOMETRY, tuple(_room()), (person, panel))
    return Scenario(
        name="paper",
        scene=scene,
        sensors=_sensors(),
        dt=dt,
        steps=40,
        description=(
            "Fig. 2: a person carrying a panel above the laser's plane stops at the left edge of "
            "the camera's view (t), then lowers the panel, which swings onto a new cell (t+1)"
        ),
        key_steps={"t": t, "t+1": t + 1},
        key_cells={
            "1": (person_row, person_col),  # the person
            "2": (person_row - 1, person_col),  # the panel at t; hidden behind it at t + 1
            "3": (person_row - 2, person_col),  # the panel at t and at t + 1
            "4": (person_row - 1, person_col - 1),  # where the lowered panel swings to
        },
        robot=_ROBOT_XY,
        window=(4.1, 9.9, 9.2, 15.0),
    )


def _crossing(rng: np.random.Generator) -> Scenario:
    x0, y0 = _ROBOT_XY
    agents = []
    # (distance ahead, direction, speed, start time): each crosses both views from side to side.
    plan = [
        (2.0, +1, 1.0, 0.0),
        (3.2, -1, 1.2, 0.4),
        (4.4, +1, 1.4, 1.0),
        (5.6, -1, 0.9, 0.2),
        (6.8, +1, 1.3, 0.0),
    ]
    for i, (d, direction, speed, start) in enumerate(plan):
        d = d + rng.uniform(-0.3, 0.3)
        speed = speed * rng.uniform(0.9, 1.1)
        start = start + rng.uniform(0.0, 0.6)
        half = d * math.tan(math.radians(30.0)) + 1.2
        a = (x0 + d, y0 - direction * half)
        b = (x0 + d + rng.uniform(-0.5, 0.5), y0 + direction * half)
        agents.append(_person(Track.from_path([a, b], speed, start_time=start), name=f"person {i}"))
    scene = Scene(PAPER_GEOMETRY, tuple(_room()), tuple(agents))
    return Scenario(
        name="crossing",
        scene=scene,
        sensors=_sensors(),
        dt=0.2,
        steps=40,
        description="five people cross both fields of view at 2-7 m, 0.9-1.5 m/s",
        robot=_ROBOT_XY,
    )


def _door(rng: np.random.Generator) -> Scenario:
    x0, y0 = _ROBOT_XY
    wall_col = 60  # x = 9.0 m
    opening = (76, 84)  # rows: a 1.2 m opening straight ahead
    walls = _room() + [
        StaticObject(_cells(20, wall_col, opening[0], wall_col + 1), (0.0, 2.5), "inner wall a"),
        StaticObject(_cells(opening[1], wall_col, 140, wall_col + 1), (0.0, 2.5), "inner wall b"),
    ]
    dt = 0.2
    # A sliding door on the robot's side of the wall: closed, then slides +y over 1.2 m at 1 m/s.
    door_x = (wall_col - 0.5) * _RES
    door_y = 0.5 * (opening[0] + opening[1]) * _RES
    open_at = 12 * dt + rng.uniform(0.0, 0.2)
    door = Agent(
        rectangle(0.08, 1.2),
        (0.0, 2.1),
        Track(
            np.array([0.0, open_at, open_at + 1.2]),
            np.array([[door_x, door_y, 0.0], [door_x, door_y, 0.0], [door_x, door_y + 1.2, 0.0]]),
        ),
        kind="other",
        name="door",
    )
    # A cart standing ahead-right, pushed away to the right (out of the camera's view).
    cart_xy = (x0 + 2.6, y0 - 0.9)
    push_at = 18 * dt + rng.uniform(0.0, 0.2)
    cart = Agent(
        rectangle(0.6, 0.4),
        (0.0, 0.9),
        Track(
            np.array([0.0, push_at, push_at + 3.0]),
            np.array(
                [[*cart_xy, 0.0], [*cart_xy, 0.0], [cart_xy[0] + 0.6, cart_xy[1] - 2.4, 0.0]]
            ),
        ),
        kind="other",
        name="cart",
    )
    visitor = _person(
        Track.from_path(
            [(door_x + 2.0, door_y), (door_x + 0.2, door_y), (x0 + 1.6, y0 + 1.4)],
            1.0,
            start_time=open_at + 1.0,
        ),
        name="visitor",
    )
    scene = Scene(PAPER_GEOMETRY, tuple(walls), (door, cart, visitor))
    return Scenario(
        name="door",
        scene=scene,
        sensors=_sensors(),
        dt=dt,
        steps=40,
        description="a sliding door opens and a cart is pushed away; a visitor walks in",
        robot=_ROBOT_XY,
    )


def _random(rng: np.random.Generator, *, walkers: int = 6) -> Scenario:
    agents = []
    for i in range(walkers):
        points = np.column_stack((rng.uniform(5.5, 10.2, 6), rng.uniform(8.5, 15.5, 6)))
        agents.append(
            _person(
                Track.from_path(points, rng.uniform(0.6, 1.4), start_time=rng.uniform(0.0, 2.0)),
                radius=rng.uniform(0.18, 0.3),
                name=f"walker {i}",
            )
        )
    scene = Scene(PAPER_GEOMETRY, tuple(_room()), tuple(agents))
    return Scenario(
        name="random",
        scene=scene,
        sensors=_sensors(noise=True),
        dt=0.2,
        steps=40,
        description=f"{walkers} random walkers in front of the robot; range noise and dropouts",
        robot=_ROBOT_XY,
    )


def _classes(rng: np.random.Generator) -> Scenario:
    x0, y0 = _ROBOT_XY

    def jitter() -> float:
        return float(rng.uniform(0.0, 0.3))

    # Each path starts and ends just outside the camera's 60 deg at its distance.
    walker = _person(
        Track.from_path([(x0 + 2.4, y0 - 2.6), (x0 + 2.4, y0 + 2.6)], 1.1, start_time=jitter()),
        name="person 0",
    )
    robot = Agent(
        circle(0.25),
        (0.0, 0.6),
        Track.from_path(
            [(x0 + 4.0, y0 - 2.6), (x0 + 4.0, y0 + 2.8)], 0.8, start_time=0.4 + jitter()
        ),
        kind="robot",
        name="robot",
    )
    # A person pushes a cart across at 5.5 m, walking 0.6 m behind it.
    cart_path = [(x0 + 5.5, y0 + 3.5), (x0 + 5.5, y0 - 2.6)]
    start = 0.2 + jitter()
    cart = Agent(
        rectangle(0.7, 0.45),
        (0.0, 0.9),
        Track.from_path(cart_path, 0.9, start_time=start),
        kind="other",
        name="cart",
    )
    pusher = _person(
        Track.from_path([(x, y + 0.6) for x, y in cart_path], 0.9, start_time=start),
        name="pusher",
    )
    # Walks in diagonally and stays near the robot: decided "human", no longer recent.
    visitor = _person(
        Track.from_path([(x0 + 7.0, y0 + 2.5), (x0 + 3.2, y0 + 0.6)], 1.0, start_time=jitter()),
        name="visitor",
    )
    scene = Scene(PAPER_GEOMETRY, tuple(_room()), (walker, robot, cart, pusher, visitor))
    return Scenario(
        name="classes",
        scene=scene,
        sensors=_sensors(),
        dt=0.2,
        steps=40,
        description=(
            "frame {free, human, robot, other}: people, a robot and a pushed cart cross both "
            "views; the laser reports only occupied, the camera classifies with a confusion "
            "matrix"
        ),
        robot=_ROBOT_XY,
        frame=CLASS_FRAME,
        classifiers=(None, Classifier()),
    )


_BUILDERS = {
    "paper": _paper,
    "crossing": _crossing,
    "door": _door,
    "random": _random,
    "classes": _classes,
}


def scenario(name: str, *, seed: int = 0) -> Scenario:
    """Build a built-in scenario.

    Parameters
    ----------
    name : {"paper", "crossing", "door", "random", "classes"}
    seed : int
        Seeds the scenario's own randomness (jittered paths, random walkers). ``paper`` is
        deterministic.

    Returns
    -------
    Scenario
    """
    if name not in _BUILDERS:
        raise ParameterError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return _BUILDERS[name](np.random.default_rng([int(seed), 0]))
