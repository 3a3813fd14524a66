"""Moving objects over time: tracks of the occupied blobs behind the dynamic flags.

The detector's flags on a walking person are intermittent: a leg is flagged *recently occupied*
in the scan it lands in, then it is simply occupied, and the flags come back at the next stride.
Tracking the flags alone breaks. :class:`Tracker` therefore tracks the **occupied blob** behind the
flags, lets only the flags start tracks, and confirms a track when the evidential grid says the
blob moved. The parameters are the fields of :class:`TrackerParams` (``track_...``):

1. **Per-cell memories**, shifted with the rolling window: the number of consecutive steps a cell
   has been decided free, and a decayed count of the steps it has been decided occupied
   (``w <- track_static_decay * w + occupied``, every step). A cell with
   ``w >= track_static_weight`` is **long occupied**: static structure. The default (2, with
   decay 0.95: occupied in three steps out of the last few dozen) is short on purpose: walls come
   into view all the time on a moving robot and must become structure quickly. Its price is the
   leg that stands for a stride, or the cells a walker just left (smeared over more steps by the
   sensor grid's hit/miss memory), which may become structure too. With
   ``track_fresh_steps = n > 0``, a cell that became occupied straight from confident free space
   (see 2) stays out of the count for its first ``n`` steps of being occupied: what a walker
   leaves behind is no structure, while a wall that comes into view enters unknown cells and
   counts at once.
2. **Measurements.** The occupied cells of the decided state (under the categorical decision,
   READING.md convention 4, the posterior's decided element has mass 1, so the state *is* the
   posterior) are linked within ``track_link_distance`` (a person's two legs) and labelled into
   blobs. A blob joined to long-occupied cells, within ``track_static_margin``, is dropped whole
   (``track_touching="drop"``): the visible end of a wall slides along the wall as the robot
   drives by, into cells that the no-return beams had cleared, and looks like a walker in every
   other way. ``"cut"`` removes only the cells within the margin and keeps the rest;
   ``"cut_moving"`` keeps what is left of a cut blob only when some of it entered confident free
   space this step (a walker beside a wall or a table). **A confirmed track's blob**
   (``track_confirmed_touching``, default ``"cut_moving"``): births and tentative tracks keep
   the drop, but a blob that ``drop`` drops, near the prediction of a confirmed track whose
   cells left behind are still free (``track_min_vacated``, as to confirm it), is cut at the
   margin of the long-occupied cells and the cells left are labelled anew; a piece that
   entered confident free space this step and that the track's association gate holds
   (``track_gate``, ``track_max_distance``) becomes a measurement that only the confirmed
   tracks it was cut for may take (it starts no track). ``"cut"`` keeps a piece with no
   free-space entry; ``"drop"`` is the rule before (every blob near structure dropped whole).
   A coasting confirmed track (its blob missed) is served the same way
   (``track_confirmed_coasting="all"``, the default); ``"trail"`` cuts for it only at the
   margin of its own trail, the long-occupied cells that its blobs held in their last steps (a
   leg that stood for three scans is long occupied: ``1 + 0.95 + 0.90 >= 2``), a piece still
   within the margin of other structure staying dropped; ``"none"`` serves only tracks
   measured the step before. A confirmed track has shown that it moves and leaves free space
   behind, so a blob beside structure at its prediction is more likely its walker beside a
   wall, or stepping off its own stance cells, than structure. A wall end sliding along the
   wall near a confirmed track is cut down to its newest cells and may be taken for a few
   steps, but the cells it leaves behind stay wall: the track's free fraction falls below
   ``track_min_vacated``, it is served no more and ends as any lost track.
   Blobs larger than ``track_max_extent`` are structure. Each blob carries its centroid, its
   number of flagged cells (``dynamic``: the conflict pairs' decision) and its number of
   **cells entered from confident free space**:
   cells decided free for at least ``track_free_steps`` consecutive steps before this one. A
   wall that comes into view enters unknown cells and a flickering wall re-enters cells it held
   a moment ago; a moving object enters free space.
3. **Motion model.** A constant-velocity Kalman filter per track, state ``(x, y, vx, vy)`` in the
   fixed frame, transition ``x' = x + vx dt``. The process noise is white acceleration of
   spectral density ``q = track_process_noise`` (m² s⁻³), per axis
   ``Q = q [[dt³/3, dt²/2], [dt²/2, dt]]``; the measurement is the blob centroid with isotropic
   noise ``R = track_measurement_sigma² I`` (it moves with the legs). A new track starts at its
   blob with zero velocity, standard deviation ``track_initial_speed_sigma`` on each velocity
   component.
4. **Association.** Predicted tracks and blobs are paired by
   :func:`scipy.optimize.linear_sum_assignment` on the squared Mahalanobis distance of the
   innovation plus ``track_evidence_weight * (1 - motion evidence)``, a blob's motion evidence
   being the fraction of its cells that are flagged or entered free space: of two blobs equally
   near a prediction, the one that moved continues the track. Pairs beyond the chi-square gate
   ``track_gate`` (2 degrees of freedom) or farther than ``track_max_distance`` are not allowed.
5. **Births** only from unpaired blobs with a flagged cell, farther than
   ``track_birth_separation`` from every track (a person's second leg starts no second track).
6. **Confirmation** once a track has ``track_min_hits`` measurements, has moved
   ``track_min_displacement`` from where it was born, moves at ``track_min_speed`` or more, its
   blob entered free space in ``track_min_free_steps`` steps, and at least ``track_min_vacated``
   of the cells its blob held in its last steps (and holds no more) are free now: a person leaves
   free space behind, the sliding end of a wall leaves wall. A confirmed track stays so.
   **Early confirmation by evidence** (``track_early_chi2``): a track whose *every* blob
   entered confident free space, whose cells left behind are free (``track_min_vacated``) and
   that moves at ``track_min_speed`` or more confirms from its second measurement on, before
   ``track_min_hits`` and ``track_min_displacement`` are reached, when the filter's velocity is
   significantly non-zero: ``v^T P_v^-1 v >= track_early_chi2``, ``P_v`` being the velocity
   block of the Kalman covariance (a chi-square test with 2 degrees of freedom; 5.99 is its
   95 % point). The test weighs the motion against the filter's own uncertainty, so it needs
   more displacement over fewer or closer steps: with the defaults, a second blob 0.25 s after
   the first passes it from 0.49 m away (2 m/s), not from 0.45 m; over three steps less
   suffices. A doubtful track (a blob with no free-space entry) waits for the fixed rule.
   ``inf`` turns it off. :meth:`Tracker.confirmation` returns a live track's conditions, one
   by one, as the step tested them (:class:`Confirmation`; the tracker confirms by it).
7. **Ends.** A track without a blob coasts on its prediction and ends after
   ``track_max_missed`` consecutive misses; while it coasts it is reported for
   ``track_report_missed`` misses only (a prediction that no blob supports is a guess). A
   confirmed track slower than ``track_min_speed`` for ``track_stop_steps`` updates has stopped
   and ends; a tentative track not confirmed within ``track_max_tentative_steps`` steps ends.
   **Memory is no measurement** (``track_unhit_steps = n > 0``, off by default; needs the
   step's hit cells, the cells a beam ended in, which :class:`evgrid.pipeline.Pipeline` passes
   from its scans): the grid holds a cell occupied after the beams stopped reaching it (a person
   walked into a sector that never returns, or out of range), so a blob none of whose cells a
   beam hit this scan starts no track, and a track paired with such blobs ``n`` scans in a row
   is not updated by them: it coasts (a miss) and ends after ``track_max_missed`` as any.
   **Re-acquisition** (``track_reacquire``, off by default): a confirmed track that found no
   blob in the association (coasting, or about to end) may take an unpaired blob with motion
   evidence (flagged, and entered confident free space: one that would start a track) under a
   gate that no longer trusts its velocity: the velocity is taken to have changed at its last
   blob, ``since`` seconds ago, by an unknown amount of ``track_initial_speed_sigma`` per
   component (the prior of a new track), ``P' = P + s^2 G G^T`` with ``G = [[since I], [I]]``.
   The blob is gated on ``P'`` as the association gates (``track_gate``,
   ``track_max_distance``), pairs are taken in order of their squared Mahalanobis distance,
   and the track is corrected with ``P'``: it keeps its id and stays confirmed, instead of a
   new tentative track starting there that must confirm anew. A walker's single visible leg
   stands still for most of a stride and then swings, and a track may take a stray blob while
   its person's is missing: both leave a good blob beyond the constant-velocity gate.
8. **Offline backfill.** :meth:`Tracker.update` returns the present only: a track is reported
   from the step it is confirmed on (the node publishes these). With
   ``track_backfill_steps = n > 0``, the step that confirms a track also puts its last ``n``
   measured tentative steps into :attr:`Tracker.backfill` as ``(steps back, stamp, record)``
   (the filtered estimates of those steps, as they were); ``evgrid run``, which writes a file
   after the fact, writes them into ``tracks.csv`` at their own steps. What is returned is the
   same with or without it.

What each mechanism is worth, on the simulated moving robot (``evgrid.sim.moving_eval``), on the
moving leg_tracker bag (``evgrid run`` and ``docs/score_moving.py``) and on the CARMEN log, is in
``docs/TRACKING.md`` ("What each mechanism is worth") and ``docs/MOVING_SIM.md``. In short: dropping
blobs joined to long-occupied cells is what keeps the bag's and the CARMEN log's false tracks
down, while in the simulation it loses most walkers (their smeared trail becomes "structure"),
where ``"cut_moving"`` finds them; cutting only for confirmed tracks
(``track_confirmed_touching``) keeps most of that gain in the simulation and one more walker on
the bag without more false tracks on the CARMEN log; ``track_min_displacement`` 0.5 m and
``track_report_missed`` 2 remove false tracks on all three.

Why not norfair, stonesoup or motpy: here the association and the confirmation read per-cell
evidence of the grid (free-space entry, long-occupied structure, flags), which none of them takes,
and the filter is the textbook four-state Kalman filter, a few lines of NumPy. Pure: arrays in,
records out; no file is read or written.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from evgrid._params import check_choices, option
from evgrid.errors import GeometryError, InputFormatError, ParameterError
from evgrid.grid import GridGeometry, shift_array

__all__ = ["Confirmation", "Measurement", "Track", "Tracker", "TrackerParams", "track_ids_for"]

_HISTORY = 8  # steps of a track's blobs kept for the vacated-cells evidence
_KEY_OFFSET = 1 << 30  # world cell indices within +-2**30 cells map to unique int64 keys


def _world_keys(geometry: GridGeometry, rows, cols) -> np.ndarray:
    """int64 keys of cells by their world lattice index (unchanged when the window moves)."""
    row0 = int(round(geometry.origin[1] / geometry.resolution))
    col0 = int(round(geometry.origin[0] / geometry.resolution))
    return ((np.asarray(rows, np.int64) + row0 + _KEY_OFFSET) << 31) + (
        np.asarray(cols, np.int64) + col0 + _KEY_OFFSET)


def _local_cells(geometry: GridGeometry, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    row0 = int(round(geometry.origin[1] / geometry.resolution))
    col0 = int(round(geometry.origin[0] / geometry.resolution))
    keys = np.asarray(keys, np.int64)
    return (keys >> 31) - _KEY_OFFSET - row0, (keys & ((1 << 31) - 1)) - _KEY_OFFSET - col0


@dataclass(frozen=True)
class TrackerParams:
    """Configuration of a :class:`Tracker`; the module docstring says what each field does.

    The ``track_`` prefix keeps the names unique among the options of ``evgrid run`` and the
    node, which are generated from the parameter records.
    """

    track_static_weight: float = option(
        2.0, help="tracks: decayed count of occupied steps that makes a cell long occupied")
    track_static_decay: float = option(
        0.95, help="tracks: decay per step of the long-occupied memory, in (0, 1)")
    track_static_margin: float = option(
        0.2, help="tracks: metres from long-occupied cells within which a blob is structure")
    track_touching: Literal["drop", "cut", "cut_moving"] = option(
        "drop", help="tracks: a blob within the margin of long-occupied cells is dropped whole, "
        "only cut at the margin, or cut and kept only when what is left entered free space")
    track_confirmed_touching: Literal["drop", "cut", "cut_moving"] = option(
        "cut_moving", help="tracks: a blob that track_touching=drop drops as structure, near a "
        "confirmed track that leaves free space behind: dropped too, or cut at the margin and "
        "what is left kept as that track's measurement when its gate holds it (cut_moving: "
        "only when what is left entered free space); births and tentative tracks keep the drop")
    track_confirmed_coasting: Literal["none", "trail", "all"] = option(
        "all", help="tracks: what a coasting confirmed track (its blob missed) cuts with "
        "track_confirmed_touching: nothing, only its own trail (long-occupied cells its blobs "
        "held in their last steps; a piece near other structure stays dropped), or any "
        "long-occupied cells, as a track measured the step before does")
    track_free_steps: int = option(
        2, help="tracks: consecutive free steps after which a cell is confidently free")
    track_fresh_steps: int = option(
        0, help="tracks: steps a cell entered from confidently free space stays out of the "
        "long-occupied memory while it stays occupied (a walker's own trail is no structure; "
        "0: off)")
    track_link_distance: float = option(
        0.35, help="tracks: occupied cells nearer than this (metres) join one blob (a person's "
        "legs)")
    track_max_extent: float = option(
        1.2, help="tracks: largest side of a blob in metres; larger blobs are structure")
    track_measurement_sigma: float = option(
        0.1, help="tracks: standard deviation of a blob centroid, metres (R = sigma^2 I)")
    track_process_noise: float = option(
        2.0, help="tracks: white-acceleration spectral density q of the constant-velocity "
        "model, m^2/s^3")
    track_initial_speed_sigma: float = option(
        1.0, help="tracks: standard deviation of each velocity component of a new track, m/s")
    track_gate: float = option(
        9.21, help="tracks: chi-square gate on the squared Mahalanobis distance (2 degrees of "
        "freedom; 9.21 keeps 99 in 100 true pairs)")
    track_max_distance: float = option(
        1.0, help="tracks: largest distance from a prediction to its blob, metres")
    track_evidence_weight: float = option(
        2.0, help="tracks: association cost added for a blob with no motion evidence")
    track_birth_separation: float = option(
        0.5, help="tracks: metres from a live track within which no track is born")
    track_min_hits: int = option(
        3, help="tracks: measurements a track needs before it is confirmed")
    track_min_displacement: float = option(
        0.5, help="tracks: metres a track must move from its birth to be confirmed")
    track_min_speed: float = option(
        0.3, help="tracks: speed (m/s) below which a track is not moving")
    track_min_free_steps: int = option(
        2, help="tracks: steps whose blob entered confidently free cells, needed to confirm")
    track_min_vacated: float = option(
        0.5, help="tracks: fraction of the cells a track's blob held in its last steps, and "
        "holds no more, that must be free now to confirm it")
    track_early_chi2: float = option(
        5.99, help="tracks: a track whose every blob entered free space confirms after 2 "
        "measurements when its velocity v is significantly non-zero, v^T P_v^-1 v >= this "
        "(chi-square, 2 degrees of freedom; 5.99: the 95 percent point; inf: off)")
    track_max_missed: int = option(
        3, help="tracks: consecutive steps without a blob after which a track ends")
    track_stop_steps: int = option(
        5, help="tracks: consecutive updates below the minimum speed that end a confirmed track")
    track_max_tentative_steps: int = option(
        15, help="tracks: steps a track may stay unconfirmed before it ends")
    track_report_missed: int = option(
        2, help="tracks: a confirmed track is reported through at most this many consecutive "
        "missed steps (it coasts on, unreported, to track_max_missed)")
    track_backfill_steps: int = option(
        0, help="tracks: offline only: when a track is confirmed, also report its last this many "
        "measured steps before (Tracker.backfill; evgrid run writes them to tracks.csv, the "
        "node publishes the present only; 0: off)")
    track_unhit_steps: int = option(
        0, help="tracks: a blob none of whose cells a beam hit this scan is the grid's memory, "
        "not a measurement: such a blob starts no track, and a track whose blobs had no hit "
        "for this many consecutive scans is not updated by them and coasts (a miss; needs the "
        "scan's hit cells, which evgrid run and the node pass; 0: off)")
    track_reacquire: bool = option(
        False, help="tracks: a confirmed track that lost its blob (coasting) is re-acquired by a "
        "new blob with motion evidence (flagged, entered free space) that its gate holds once its "
        "velocity is no longer trusted (a velocity change of track_initial_speed_sigma since its "
        "last blob), instead of a new tentative track starting there")
    track_max_range: float | None = option(
        None, help="tracks: ignore blobs farther than this from the sensor, metres "
        "(default: no limit)")

    def __post_init__(self) -> None:
        check_choices(self)
        positive = ("track_static_weight", "track_measurement_sigma", "track_process_noise",
                    "track_initial_speed_sigma", "track_gate", "track_max_distance",
                    "track_max_extent")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
        non_negative = ("track_static_margin", "track_link_distance", "track_evidence_weight",
                        "track_birth_separation", "track_min_displacement", "track_min_speed")
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParameterError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0.0 < self.track_static_decay < 1.0:
            raise ParameterError(
                f"track_static_decay must be in (0, 1), got {self.track_static_decay!r}"
            )
        counts = ("track_free_steps", "track_fresh_steps", "track_report_missed",
                  "track_backfill_steps", "track_min_hits", "track_min_free_steps",
                  "track_max_missed", "track_stop_steps", "track_max_tentative_steps",
                  "track_unhit_steps")
        for name in counts:
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ParameterError(f"{name} must be an integer >= 0, got {value!r}")
        early = self.track_early_chi2
        if not (isinstance(early, (int, float)) and early > 0 and not math.isnan(early)):
            raise ParameterError(f"track_early_chi2 must be > 0 (inf: off), got {early!r}")
        limit = self.track_max_range
        if limit is not None and not (math.isfinite(limit) and limit > 0):
            raise ParameterError(f"track_max_range must be > 0 metres or None, got {limit!r}")


@dataclass(frozen=True)
class Measurement:
    """One blob of occupied cells seen at a step.

    Attributes
    ----------
    x, y : float
        Centroid of the cells' centres in the fixed frame, metres.
    cells : int
        Number of occupied cells.
    flagged : int
        Cells flagged dynamic (recently occupied) in the blob or next to it.
    entered_free : int
        Cells that were confidently free before this step.
    hit : int or None
        Cells a beam ended in this step (None: the step's hit cells were not given).
    """

    x: float
    y: float
    cells: int
    flagged: int
    entered_free: int
    hit: int | None = None

    @property
    def motion_evidence(self) -> float:
        """Fraction of the blob's cells that are flagged or entered free space, in [0, 1]."""
        return min(1.0, max(self.flagged, self.entered_free) / max(self.cells, 1))


@dataclass(frozen=True)
class Track:
    """A tracked object at one step.

    Attributes
    ----------
    id : int
        Unique within a :class:`Tracker`, from 1, never reused.
    x, y : float
        Position in the fixed frame, metres (the filtered estimate).
    vx, vy : float
        Velocity in the fixed frame, m/s.
    age : int
        Steps since the track was born (0 at birth).
    hits : int
        Steps it had a blob.
    missed : int
        Consecutive steps without a blob (0: measured this step).
    confirmed : bool
        Whether it has been confirmed as moving.
    """

    id: int
    x: float
    y: float
    vx: float
    vy: float
    age: int
    hits: int
    missed: int
    confirmed: bool

    @property
    def speed(self) -> float:
        """``hypot(vx, vy)``, m/s."""
        return math.hypot(self.vx, self.vy)


@dataclass(eq=False)
class _State:
    id: int
    mean: np.ndarray  # (4,) x, y, vx, vy
    cov: np.ndarray  # (4, 4)
    born_xy: tuple[float, float]
    age: int = 0
    hits: int = 1
    missed: int = 0
    free_steps: int = 0
    slow_steps: int = 0
    confirmed: bool = False
    max_displacement: float = 0.0
    vacated: float = 0.0
    unhit: int = 0  # consecutive paired blobs that no beam hit (track_unhit_steps)
    since: float = 0.0  # seconds since its last blob (track_reacquire)
    history: deque = field(default_factory=lambda: deque(maxlen=_HISTORY))
    past: list = field(default_factory=list)  # (update, stamp, Track): measured, tentative

    def record(self) -> Track:
        x, y, vx, vy = (float(v) for v in self.mean)
        return Track(self.id, x, y, vx, vy, self.age, self.hits, self.missed, self.confirmed)


class Tracker:
    """Tracks of moving objects from a detector's steps (see the module docstring).

    Parameters
    ----------
    params : TrackerParams, optional

    Examples
    --------
    A 2 x 2-cell blob that walks one cell (0.1 m) per 0.1 s step across free space:

    >>> geo = GridGeometry(0.1, (20, 40))
    >>> tracker = Tracker()
    >>> for k in range(8):
    ...     state = np.zeros(geo.shape, np.int8)
    ...     state[9:11, 5 + k:7 + k] = 1
    ...     dynamic = np.zeros(geo.shape, bool); dynamic[9:11, 6 + k] = True
    ...     tracks = tracker.update(0.1 * k, geo, state, dynamic)
    >>> [(t.id, round(t.vx, 1), round(t.vy, 1), t.confirmed) for t in tracks]
    [(1, 1.0, 0.0, True)]
    """

    def __init__(self, params: TrackerParams | None = None) -> None:
        if params is None:
            params = TrackerParams()
        if not isinstance(params, TrackerParams):
            raise ParameterError(f"params must be a TrackerParams, got {type(params).__name__}")
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget every track and every per-cell memory (ids keep counting up)."""
        self._tracks: list[_State] = []
        self._geometry: GridGeometry | None = None
        self._free_run: np.ndarray | None = None
        self._occupied_weight: np.ndarray | None = None
        self._fresh_run: np.ndarray | None = None
        self._stamp: float | None = None
        self.measurements: list[Measurement] = []
        self.ended: list[Track] = []
        self.backfill: list[tuple[int, float, Track]] = []
        self._updates = 0
        if not hasattr(self, "_next_id"):
            self._next_id = 1

    @property
    def tracks(self) -> list[Track]:
        """Every live track, tentative or confirmed, by id."""
        return [t.record() for t in self._tracks]

    @property
    def long_occupied(self) -> np.ndarray | None:
        """(H, W) bool: the cells the tracker holds for static structure (None before a step)."""
        if self._occupied_weight is None:
            return None
        return self._occupied_weight >= self.params.track_static_weight

    # -- per-cell memories ------------------------------------------------------------------

    def _follow(self, geometry: GridGeometry) -> None:
        """Keep the memories on the world cells when the window moves by whole cells."""
        previous = self._geometry
        self._geometry = geometry
        if previous is None or self._free_run is None:
            self._start_memories(geometry)
            return
        if previous == geometry:
            return
        drow = (geometry.origin[1] - previous.origin[1]) / geometry.resolution
        dcol = (geometry.origin[0] - previous.origin[0]) / geometry.resolution
        whole = abs(drow - round(drow)) < 1e-6 and abs(dcol - round(dcol)) < 1e-6
        if (previous.shape == geometry.shape and previous.resolution == geometry.resolution
                and previous.frame_id == geometry.frame_id and whole):
            rows, cols = int(round(drow)), int(round(dcol))
            assert self._occupied_weight is not None and self._fresh_run is not None
            self._free_run = shift_array(self._free_run, rows, cols, fill=0)
            self._occupied_weight = shift_array(self._occupied_weight, rows, cols, fill=0.0)
            self._fresh_run = shift_array(self._fresh_run, rows, cols, fill=0)
        else:  # a new lattice: the memories start over, the tracks (in metres) go on
            self._start_memories(geometry)

    def _start_memories(self, geometry: GridGeometry) -> None:
        self._free_run = np.zeros(geometry.shape, np.int32)
        self._occupied_weight = np.zeros(geometry.shape, np.float32)
        self._fresh_run = np.zeros(geometry.shape, np.int32)

    # -- measurements -----------------------------------------------------------------------

    def _measure(self, geometry, occupied, dynamic, was_free, sensor_pose,
                 hit=None) -> list[Measurement]:
        """The step's blobs, computed on the occupied cells only (they are few: sparse)."""
        p = self.params
        res = geometry.resolution
        self._blob_keys: list[np.ndarray] = []  # world keys of each blob's cells
        self._blob_for: list[frozenset[int] | None] = []  # cut pieces: their tracks' ids
        cells = np.argwhere(occupied)  # (N, 2) rows, cols
        if len(cells) == 0:
            return []
        assert self._occupied_weight is not None  # step() has called _follow()
        static = np.argwhere(self._occupied_weight >= p.track_static_weight)
        near = np.zeros(len(cells), bool)
        removed = np.zeros((0, 2), np.int64)
        if len(static):
            margin = p.track_static_margin / res + 1e-9
            distance, _ = cKDTree(static).query(cells, k=1, distance_upper_bound=margin + 1.0)
            near = distance <= margin
            if p.track_touching != "drop":
                removed = cells[near]
                cells, near = cells[~near], near[~near]
                if len(cells) == 0:
                    return []
        count, blob = self._label(cells, res)
        keep = np.ones(count, bool)
        if near.any():  # touching == "drop": a blob within the margin of structure is structure
            keep[blob[near]] = False
        touching = ~keep
        stats = self._stats(geometry, cells, blob, count, dynamic, was_free, hit)
        keep &= stats["small"]
        entered = stats["entered"]
        if p.track_touching == "cut_moving" and len(removed):
            # a blob cut at the margin is kept only when what is left entered free space
            reach = max(p.track_link_distance / res, math.sqrt(2.0)) + 1e-9
            gap, _ = cKDTree(removed).query(cells, k=1, distance_upper_bound=reach + 1.0)
            was_cut = np.zeros(count, bool)
            was_cut[blob[gap <= reach]] = True
            keep &= ~was_cut | (entered > 0)
        found = []
        keys = _world_keys(geometry, cells[:, 0], cells[:, 1])
        order = np.argsort(blob, kind="stable")
        starts = np.searchsorted(blob[order], np.arange(count + 1))
        for k in np.nonzero(keep)[0]:
            m = self._measurement(stats, int(k), sensor_pose)
            if m is None:
                continue
            found.append(m)
            self._blob_keys.append(keys[order[starts[k]:starts[k + 1]]])
            self._blob_for.append(None)
        if p.track_confirmed_touching != "drop" and touching.any():
            dropped = touching[blob]
            self._cut_for_confirmed(geometry, cells[dropped], blob[dropped], near[dropped],
                                    static, dynamic, was_free, hit, sensor_pose, found)
        return found

    def _label(self, cells: np.ndarray, res: float) -> tuple[int, np.ndarray]:
        """Cells nearer than the link distance, or touching (8-connected), are one blob."""
        link = max(self.params.track_link_distance / res, math.sqrt(2.0)) + 1e-9
        pairs = cKDTree(cells).query_pairs(link, output_type="ndarray")
        n = len(cells)
        graph = coo_matrix((np.ones(len(pairs), bool), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        count, blob = connected_components(graph, directed=False)
        return int(count), blob

    def _stats(self, geometry, cells, blob, count, dynamic, was_free, hit) -> dict:
        """Per blob: size, whether it is small enough, flagged, entered and hit cells, centroid."""
        p = self.params
        res = geometry.resolution
        rows, cols = cells[:, 0], cells[:, 1]
        n = len(cells)
        size = np.bincount(blob, minlength=count)
        extent = np.zeros((count, 2), np.int64)
        for axis, values in enumerate((rows, cols)):
            high = np.full(count, np.iinfo(np.int64).min)
            low = np.full(count, np.iinfo(np.int64).max)
            np.maximum.at(high, blob, values)
            np.minimum.at(low, blob, values)
            extent[:, axis] = high - low + 1
        small = extent.max(axis=1) <= int(math.ceil(p.track_max_extent / res - 1e-9))
        # flagged: a dynamic cell in the blob or next to it (a flag sits on the cell a leg entered)
        padded = np.pad(np.asarray(dynamic, bool), 1)
        flag_near = np.zeros(n, bool)
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                flag_near |= padded[rows + dr, cols + dc]
        flagged = np.bincount(blob, weights=flag_near, minlength=count)
        entered = np.bincount(blob, weights=was_free[rows, cols], minlength=count)
        hits = None if hit is None else np.bincount(blob, weights=hit[rows, cols], minlength=count)
        mean_row = np.bincount(blob, weights=rows, minlength=count) / np.maximum(size, 1)
        mean_col = np.bincount(blob, weights=cols, minlength=count) / np.maximum(size, 1)
        xs, ys = geometry.cell_to_world(mean_row, mean_col)
        return {"size": size, "small": small, "flagged": flagged, "entered": entered,
                "hits": hits, "xs": xs, "ys": ys}

    def _measurement(self, stats: dict, k: int, sensor_pose) -> Measurement | None:
        """Blob ``k`` as a measurement (None beyond ``track_max_range``)."""
        p = self.params
        x, y = float(stats["xs"][k]), float(stats["ys"][k])
        if sensor_pose is not None and p.track_max_range is not None:
            if math.hypot(x - sensor_pose[0], y - sensor_pose[1]) > p.track_max_range:
                return None
        hits = stats["hits"]
        return Measurement(x=x, y=y, cells=int(stats["size"][k]),
                           flagged=int(stats["flagged"][k]),
                           entered_free=int(stats["entered"][k]),
                           hit=None if hits is None else int(hits[k]))

    def _cut_for_confirmed(self, geometry, cells, labels, near, static, dynamic, was_free, hit,
                           sensor_pose, found: list[Measurement]) -> None:
        """``track_confirmed_touching``: the blobs dropped as structure (``cells``, their blob
        ``labels``, ``near``: each cell within the margin of the long-occupied cells, as
        :meth:`_measure` found) that come near a confirmed track's prediction are cut at the
        margin of the long-occupied cells (a coasting track's, with
        ``track_confirmed_coasting="trail"``, at the margin of its own trail only; a piece near
        other structure stays dropped) and relabelled. A piece small enough, that entered free
        space (``cut_moving``) and that the track's gate holds (:meth:`_gated_distance`) is
        appended to ``found`` as a measurement that only the confirmed tracks it was cut for may
        take."""
        p = self.params
        # tracks that still leave free space behind (the confirmation's evidence): a track
        # that took a wall end's blob leaves wall behind and is served no more
        serving = [t for t in self._tracks if t.confirmed
                   and (t.missed == 0 or p.track_confirmed_coasting != "none")
                   and t.vacated >= p.track_min_vacated]
        if not serving:
            return
        pieces = self._cut_pieces(geometry, cells, labels, near, static, dynamic, was_free, hit,
                                  sensor_pose, serving)
        for m, piece, ids in pieces.values():
            found.append(m)
            self._blob_keys.append(piece)
            self._blob_for.append(frozenset(ids))

    def _cut_pieces(self, geometry, cells, labels, near, static, dynamic, was_free, hit,
                    sensor_pose, serving) -> dict[bytes, tuple[Measurement, np.ndarray, set[int]]]:
        """The cut of :meth:`_cut_for_confirmed` for the tracks ``serving``: per piece (keyed by
        its sorted world keys) its measurement, its world keys and the ids of the tracks whose
        gate holds it."""
        p = self.params
        res = geometry.resolution
        margin = p.track_static_margin / res + 1e-9
        reach = (p.track_max_distance + p.track_max_extent) / res
        static_keys = None  # the long-occupied cells' world keys, for a trail's cut
        pieces: dict[bytes, tuple[Measurement, np.ndarray, set[int]]] = {}
        for track in serving:
            r, c = geometry.world_to_cell(float(track.mean[0]), float(track.mean[1]))
            inside = np.hypot(cells[:, 0] - r, cells[:, 1] - c) <= reach
            if not inside.any():
                continue
            in_region = np.isin(labels, labels[inside])  # whole blobs, not cut by the reach
            region = cells[in_region]
            blocking = static[:0]
            if track.missed > 0 and p.track_confirmed_coasting == "trail":
                if static_keys is None:
                    static_keys = _world_keys(geometry, static[:, 0], static[:, 1])
                trail = (np.concatenate(list(track.history)) if track.history
                         else np.zeros(0, np.int64))
                own = np.isin(static_keys, trail)
                cut_by, blocking = static[own], static[~own]
                if not len(cut_by):
                    continue
                distance, _ = cKDTree(cut_by).query(region, k=1,
                                                    distance_upper_bound=margin + 1.0)
                left = region[distance > margin]
            else:  # cut at the margin of every long-occupied cell: what _measure measured
                left = region[~near[in_region]]
            if len(left) == 0:
                continue
            count, blob = self._label(left, res)
            usable = np.ones(count, bool)
            if len(blocking):
                gap, _ = cKDTree(blocking).query(left, k=1, distance_upper_bound=margin + 1.0)
                usable[blob[gap <= margin]] = False  # still near other structure: structure
            stats = self._stats(geometry, left, blob, count, dynamic, was_free, hit)
            usable &= stats["small"]
            if p.track_confirmed_touching == "cut_moving":
                usable &= stats["entered"] > 0
            keys = _world_keys(geometry, left[:, 0], left[:, 1])
            for k in np.nonzero(usable)[0]:
                m = self._measurement(stats, int(k), sensor_pose)
                if m is None or self._gated_distance(track, m) is None:
                    continue
                piece = np.sort(keys[blob == k])
                entry = pieces.setdefault(piece.tobytes(), (m, piece, set()))
                entry[2].add(track.id)
        return pieces

    # -- the step ---------------------------------------------------------------------------

    def update(
        self,
        stamp: float,
        geometry: GridGeometry,
        state,
        dynamic,
        *,
        sensor_pose=None,
        occupied_index: int = 1,
        free_index: int = 0,
        hit=None,
    ) -> list[Track]:
        """Take one detector step and return the confirmed tracks.

        Parameters
        ----------
        stamp : float
            The step's stamp, seconds. A stamp that does not increase (CARMEN logs step back a
            little now and then) predicts nothing: ``dt = 0``.
        geometry : GridGeometry
            The step's window in the fixed frame (a rolling window moves by whole cells; the
            memories follow it).
        state : (H, W) array_like of int
            The detector's decided state (``res.state``: -1 unknown, else the element index).
            Under the categorical decision (the paper's, READING.md convention 4) this is the
            posterior exactly: the decided element has mass 1.
        dynamic : (H, W) array_like of bool
            The step's recently occupied cells (``res.recently_occupied``): the conflict pairs'
            decision, which alone may start a track.
        sensor_pose : (x, y, yaw), optional, keyword-only
            The first sensor's pose in the fixed frame, for ``track_max_range``.
        occupied_index, free_index : int, keyword-only
            The frame elements read as occupied and free.
        hit : (H, W) array_like of bool, optional, keyword-only
            The cells a beam of this step's scans ended in (a return). With
            ``track_unhit_steps = n > 0``, a blob with none of them is the grid's memory of
            something no longer seen: it starts no track, and a track paired with such blobs
            ``n`` scans in a row is not updated by them and coasts. Without it (None), or with
            the option 0, every blob measures, as before.

        Returns
        -------
        list of Track
            The confirmed tracks after this step (coasting ones included), by id.

        Raises
        ------
        GeometryError
            ``state``, ``dynamic`` or ``hit`` does not have ``geometry.shape``.
        InputFormatError
            A non-finite stamp.
        """
        p = self.params
        state = np.asarray(state)
        dynamic = np.asarray(dynamic, dtype=bool)
        shape = tuple(geometry.shape)
        arrays = [("state", state), ("dynamic", dynamic)]
        if hit is not None:
            hit = np.asarray(hit, dtype=bool)
            arrays.append(("hit", hit))
        for name, array in arrays:
            if array.shape != shape:
                raise GeometryError(f"{name} has shape {array.shape}, the geometry says {shape}")
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise InputFormatError(f"tracker stamp must be finite, got {stamp!r}")
        dt = 0.0 if self._stamp is None else max(stamp - self._stamp, 0.0)
        self._stamp = stamp if self._stamp is None else max(stamp, self._stamp)
        self._follow(geometry)
        assert self._free_run is not None and self._occupied_weight is not None  # _follow set them
        occupied = state == occupied_index
        free = state == free_index
        was_free = self._free_run >= max(p.track_free_steps, 1)
        for track in self._tracks:  # predicted first: the confirmed tracks' cut reads them
            track.age += 1
            self._predict(track, dt)
        measurements = self._measure(geometry, occupied, dynamic, was_free, sensor_pose,
                                     hit if p.track_unhit_steps else None)
        self.measurements = measurements
        # the memories take this step after it was measured against them
        self._free_run = np.where(free, self._free_run + 1, 0).astype(np.int32)
        # a cell entered from confident free space stays out of the structure memory for
        # track_fresh_steps steps while it stays occupied (what a walker leaves behind)
        assert self._fresh_run is not None  # _follow set it
        self._fresh_run = np.where(occupied & was_free, 1,
                                   np.where(occupied & (self._fresh_run > 0),
                                            self._fresh_run + 1, 0)).astype(np.int32)
        counted = occupied & ~((self._fresh_run > 0)
                               & (self._fresh_run <= p.track_fresh_steps))
        weight = self._occupied_weight
        self._occupied_weight = (p.track_static_decay * weight + counted).astype(np.float32)

        pairs = self._associate(measurements)
        assigned = set()
        for ti, mi in pairs:
            track = self._tracks[ti]
            if measurements[mi].hit == 0:  # memory, not a measurement (track_unhit_steps)
                track.unhit += 1
                if track.unhit >= p.track_unhit_steps:
                    continue  # the track coasts: a miss
            else:
                track.unhit = 0
            self._correct(self._tracks[ti], measurements[mi])
            self._vacate(self._tracks[ti], self._blob_keys[mi], geometry, free)
            assigned.add(ti)
        for ti, track in enumerate(self._tracks):
            if ti not in assigned:
                track.missed += 1
        used = {mi for _, mi in pairs}
        if p.track_reacquire:
            for ti, mi in self._reacquire(measurements, used, assigned):
                self._vacate(self._tracks[ti], self._blob_keys[mi], geometry, free)
                assigned.add(ti)
                used.add(mi)
        for mi, m in enumerate(measurements):
            if mi in used or m.flagged == 0 or m.hit == 0 or self._blob_for[mi] is not None:
                continue
            if any(math.hypot(m.x - t.mean[0], m.y - t.mean[1]) < p.track_birth_separation
                   for t in self._tracks):
                continue
            self._tracks.append(self._birth(m))
            self._tracks[-1].history.append(self._blob_keys[mi])
        self._confirm_and_end()
        if p.track_backfill_steps:
            for track in self._tracks:
                if not track.confirmed and track.missed == 0:
                    track.past.append((self._updates, stamp, track.record()))
        self._updates += 1
        return [t.record() for t in self._tracks
                if t.confirmed and t.missed <= p.track_report_missed]

    def _predict(self, track: _State, dt: float) -> None:
        q = self.params.track_process_noise
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q1 = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = Q1
        Q[np.ix_([1, 3], [1, 3])] = Q1
        track.mean = F @ track.mean
        track.cov = F @ track.cov @ F.T + Q
        track.since += dt

    def _manoeuvre(self, track: _State) -> np.ndarray:
        """The track's covariance had its velocity changed by ``track_initial_speed_sigma`` (per
        component, unknown) at its last blob, ``since`` seconds ago: ``P + s^2 G G^T``,
        ``G = [[since I], [I]]``."""
        sigma2 = self.params.track_initial_speed_sigma ** 2
        G = np.vstack((track.since * np.eye(2), np.eye(2)))
        return track.cov + sigma2 * (G @ G.T)

    def _reacquire(self, measurements: list[Measurement], used: set,
                   assigned: set) -> list[tuple[int, int]]:
        """Re-acquisition (``track_reacquire``): confirmed tracks that missed this step and the
        unpaired blobs with motion evidence that would start a track, paired greedily by the
        squared Mahalanobis distance under the manoeuvre covariance (:meth:`_manoeuvre`), gated
        as the association is; each pair's track is corrected with that covariance."""
        candidates = []
        for ti, track in enumerate(self._tracks):
            if not track.confirmed or ti in assigned:
                continue
            cov = self._manoeuvre(track)
            for mi, m in enumerate(measurements):
                if (mi in used or m.flagged == 0 or m.entered_free == 0 or m.hit == 0
                        or self._blob_for[mi] is not None):
                    continue
                d2 = self._gated_distance(track, m, cov)
                if d2 is not None:
                    candidates.append((d2, ti, mi))
        pairs: list[tuple[int, int]] = []
        for _, ti, mi in sorted(candidates):
            if ti in assigned or mi in used or any(ti == a or mi == b for a, b in pairs):
                continue
            track = self._tracks[ti]
            track.cov = self._manoeuvre(track)
            track.unhit = 0
            self._correct(track, measurements[mi])
            pairs.append((ti, mi))
        return pairs

    def _innovation(self, track: _State, m: Measurement, cov: np.ndarray | None = None):
        """The blob's innovation and its covariance ``S`` (of ``cov``, the track's by default)."""
        r = self.params.track_measurement_sigma ** 2
        innovation = np.array([m.x - track.mean[0], m.y - track.mean[1]])
        S = (track.cov if cov is None else cov)[:2, :2] + r * np.eye(2)
        return innovation, S

    def _gated_distance(self, track: _State, m: Measurement,
                        cov: np.ndarray | None = None) -> float | None:
        """The squared Mahalanobis distance of ``m`` from the track's prediction (under
        ``cov``, the track's by default), or None beyond ``track_max_distance`` or the gate."""
        p = self.params
        innovation, S = self._innovation(track, m, cov)
        if math.hypot(*innovation) > p.track_max_distance:
            return None
        d2 = float(innovation @ np.linalg.solve(S, innovation))
        return None if d2 > p.track_gate else d2

    def _associate(self, measurements: list[Measurement]) -> list[tuple[int, int]]:
        p = self.params
        if not self._tracks or not measurements:
            return []
        big = 1e9
        cost = np.full((len(self._tracks), len(measurements)), big)
        for ti, track in enumerate(self._tracks):
            for mi, m in enumerate(measurements):
                only = self._blob_for[mi]
                if only is not None and track.id not in only:
                    continue  # a blob cut for confirmed tracks is theirs alone
                d2 = self._gated_distance(track, m)
                if d2 is None:
                    continue
                cost[ti, mi] = d2 + p.track_evidence_weight * (1.0 - m.motion_evidence)
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] < big]

    def _correct(self, track: _State, m: Measurement) -> None:
        innovation, S = self._innovation(track, m)
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        gain = track.cov @ H.T @ np.linalg.inv(S)
        track.mean = track.mean + gain @ innovation
        track.cov = (np.eye(4) - gain @ H) @ track.cov
        track.cov = 0.5 * (track.cov + track.cov.T)
        track.hits += 1
        track.missed = 0
        track.since = 0.0
        if m.entered_free > 0:
            track.free_steps += 1
        track.max_displacement = max(
            track.max_displacement,
            math.hypot(track.mean[0] - track.born_xy[0], track.mean[1] - track.born_xy[1]),
        )
        speed = math.hypot(track.mean[2], track.mean[3])
        track.slow_steps = track.slow_steps + 1 if speed < self.params.track_min_speed else 0

    def _vacate(self, track: _State, keys: np.ndarray, geometry: GridGeometry, free) -> None:
        """How much of where the track's blob was (not where it is) is free now."""
        if track.history:
            past = np.setdiff1d(np.concatenate(list(track.history)), keys)
            rows, cols = _local_cells(geometry, past)
            inside = geometry.contains(rows, cols)
            if inside.any():
                track.vacated = float(free[rows[inside], cols[inside]].mean())
        track.history.append(keys)

    def _birth(self, m: Measurement) -> _State:
        p = self.params
        cov = np.diag([p.track_measurement_sigma ** 2] * 2 + [p.track_initial_speed_sigma ** 2] * 2)
        track = _State(self._next_id, np.array([m.x, m.y, 0.0, 0.0]), cov, (m.x, m.y))
        if m.entered_free > 0:
            track.free_steps = 1
        self._next_id += 1
        return track

    def _confirm_and_end(self) -> None:
        p = self.params
        kept = []
        self.ended = []
        self.backfill = []
        for track in self._tracks:
            if not track.confirmed and self._check(track).confirms:
                track.confirmed = True
                if p.track_backfill_steps:
                    self.backfill.extend(
                        (self._updates - update, stamp, dataclasses.replace(record, confirmed=True))
                        for update, stamp, record in track.past[-p.track_backfill_steps:])
                track.past = []
                track.slow_steps = 0
            over = (track.missed > p.track_max_missed
                    or (track.confirmed and track.slow_steps >= p.track_stop_steps)
                    or (not track.confirmed and track.age > p.track_max_tentative_steps))
            if over:
                self.ended.append(track.record())
            else:
                kept.append(track)
        self._tracks = kept

    def _check(self, track: _State) -> Confirmation:
        p = self.params
        return Confirmation(
            hits=track.hits >= p.track_min_hits,
            displacement=track.max_displacement >= p.track_min_displacement,
            speed=math.hypot(track.mean[2], track.mean[3]) >= p.track_min_speed,
            free_steps=track.free_steps >= p.track_min_free_steps,
            vacated=track.vacated >= p.track_min_vacated,
            two_hits=track.hits >= 2,
            every_free=track.free_steps >= track.hits,
            measured=track.missed == 0,
            chi2=_velocity_chi2(track),
            early_chi2=p.track_early_chi2,
        )

    def confirmation(self, track_id: int) -> Confirmation:
        """The confirmation conditions (rule 6) of a live track after the last step, as
        :meth:`update` tested them (read only; for a confirmed track, as they stand now).

        Parameters
        ----------
        track_id : int
            The :attr:`Track.id` of a live track (:attr:`tracks`).

        Returns
        -------
        Confirmation

        Raises
        ------
        ParameterError
            No live track has that id.
        """
        for track in self._tracks:
            if track.id == track_id:
                return self._check(track)
        raise ParameterError(f"no live track has id {track_id!r}; live: "
                             f"{[t.id for t in self._tracks]}")


@dataclass(frozen=True)
class Confirmation:
    """Which of rule 6's conditions a track meets (:meth:`Tracker.confirmation`).

    Attributes
    ----------
    hits, displacement, speed, free_steps, vacated : bool
        ``track_min_hits`` measurements; ``track_min_displacement`` from its birth (the
        filtered position's largest); moving at ``track_min_speed`` (the filter's velocity);
        ``track_min_free_steps`` steps whose blob entered confident free space;
        ``track_min_vacated`` of the cells left behind free.
    two_hits : bool
        2 measurements or more (the filter has a velocity only then; the early rule's least).
    every_free : bool
        Every blob entered confident free space (the early rule's evidence).
    measured : bool
        It had a blob this step (the early rule confirms only then).
    chi2 : float
        ``v^T P_v^-1 v``, the early rule's test statistic.
    early_chi2 : float
        ``track_early_chi2`` (``inf``: the early rule is off).
    """

    hits: bool
    displacement: bool
    speed: bool
    free_steps: bool
    vacated: bool
    two_hits: bool
    every_free: bool
    measured: bool
    chi2: float
    early_chi2: float

    @property
    def fixed(self) -> bool:
        """The fixed rule's own conditions: hits, displacement and free-space steps."""
        return self.hits and self.displacement and self.free_steps

    @property
    def early(self) -> bool:
        """The early rule's own conditions: 2 measurements or more, measured this step, every
        blob entered free space, ``chi2 >= early_chi2`` (never when ``early_chi2`` is inf)."""
        return (math.isfinite(self.early_chi2) and self.two_hits and self.measured
                and self.every_free and self.chi2 >= self.early_chi2)

    @property
    def confirms(self) -> bool:
        """Moving (speed, vacated) and the fixed or the early rule: what confirms a track."""
        return self.speed and self.vacated and (self.fixed or self.early)


def _velocity_chi2(track: _State) -> float:
    """``v^T P_v^-1 v``: how far the filtered velocity is from zero, in its own uncertainty."""
    velocity = track.mean[2:]
    return float(velocity @ np.linalg.solve(track.cov[2:, 2:], velocity))


def track_ids_for(points, tracks, *, radius: float = 0.5) -> list[int | None]:
    """The id of the nearest track within ``radius`` of each point (None: none that near).

    Parameters
    ----------
    points : (N, 2) array_like of float
        Positions in the tracks' frame (for example objects' centroids).
    tracks : sequence of Track
    radius : float, keyword-only
        Metres.

    Returns
    -------
    list of int or None, length N

    Examples
    --------
    >>> t = Track(7, 1.0, 0.0, 0.5, 0.0, 4, 4, 0, True)
    >>> track_ids_for([[1.2, 0.1], [3.0, 0.0]], [t])
    [7, None]
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not tracks:
        return [None] * len(pts)
    where = np.array([[t.x, t.y] for t in tracks])
    ids = [t.id for t in tracks]
    out: list[int | None] = []
    for x, y in pts:
        d = np.hypot(where[:, 0] - x, where[:, 1] - y)
        k = int(np.argmin(d))
        out.append(ids[k] if d[k] <= radius else None)
    return out
