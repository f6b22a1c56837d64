"""The object's workspace within one grasp: straight-line travel along each palm axis.

For a grasp of the physical simulated hand (joint stops, one-sided tendons, rest angles:
:mod:`~underhand_cli.sim.stops`), :func:`line_travel` pushes the POM along one palm axis in
one direction in steps of ``step_m``, holding the other controlled position coordinates where
they started (Model O: the other two; the planar T42: the other in-plane one; the orientation
is free), by resolved-rate control on the finite-difference Jacobian of the POM position by
the motors, each step solved with the stops. The line ends where the hand can no longer follow
it, and the reason is what blocks it then:

* ``joint stop``: a joint sits on its hard stop (the Jacobian lost the rank it needs);
* ``slack tendon``: a tendon went slack (it cannot push);
* ``fold``: the equilibrium vanished (the solver finds no stable minimum: a snap-through)
  or the Jacobian is singular with every joint free and every tendon taut;
* ``out of plane``: the axis is normal to a planar hand's finger plane (no travel at all);
* ``limit``: the line reached ``max_travel_m``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import contact_centres
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, compose
from underhand_cli.sim.closing import GraspObject, close_grasps
from underhand_cli.sim.grasps import Grasp
from underhand_cli.sim.stops import solve_with_stops

__all__ = [
    "AXES",
    "REASONS",
    "GraspWorkspace",
    "LineTravel",
    "grasp_workspace",
    "letter_fits",
    "line_travel",
    "measure_workspace",
    "trace_letters",
    "trace_path",
]

FloatArray = npt.NDArray[np.float64]

AXES = ("x", "y", "z")

#: What can end a line (module docstring).
REASONS = ("joint stop", "slack tendon", "fold", "out of plane", "limit")

#: Largest motor change of one control step, rad.
_MAX_DU_RAD = 0.05
#: Finite-difference motor increment of the Jacobian, rad.
_FD_RAD = 1e-3
#: A step counts as on the line when the controlled coordinates are within this, m.
_ON_LINE_M = 0.25e-3
#: Corrections tried per step before the line ends.
_CORRECTIONS = 3


@dataclass(frozen=True)
class LineTravel:
    """How far the object went along one axis in one direction.

    Attributes:
        axis: ``x``, ``y`` or ``z`` (palm frame).
        sign: +1 or -1.
        travel_m: Distance reached along the line, m.
        reason: What ended it (module docstring).
    """

    axis: str
    sign: int
    travel_m: float
    reason: str


@dataclass(frozen=True)
class GraspWorkspace:
    """The six lines of one grasp (``x+, x-, y+, y-, z+, z-``)."""

    lines: tuple[LineTravel, ...]

    def travel(self, axis: str, sign: int) -> float:
        """The travel of one line, m."""
        return next(t.travel_m for t in self.lines if t.axis == axis and t.sign == sign)

    def span(self, axis: str) -> float:
        """``travel(+) + travel(-)`` along ``axis``, m."""
        return self.travel(axis, 1) + self.travel(axis, -1)


def _pom_position(model: MotionModel, grasp: Grasp, c: FloatArray) -> FloatArray:
    g = model.grasp_frames(c[None])
    p = compose(Pose(g.R[0], g.t[0]), grasp.pom_in_grasp)
    return np.asarray(p.t, dtype=np.float64).reshape(3)


def _controlled(model: MotionModel) -> list[int]:
    """Palm axes the motors can steer: all three, or the finger plane of a planar hand."""
    axes = model.arrays.axes
    if model.hand.n_fingers >= 3:
        return [0, 1, 2]
    normal = axes[0] / np.linalg.norm(axes[0])
    return [k for k in range(3) if abs(normal[k]) < 0.5]


def _reason(model: MotionModel, c: FloatArray, motors: FloatArray, solved: bool) -> str:
    lim = model.hand.joint_limits
    tol = 1e-4
    if not solved:
        return "fold"
    if np.any((c <= lim[:, 0] + tol) | (c >= lim[:, 1] - tol)):
        return "joint stop"
    arrays = model.arrays
    r = arrays.radii
    stretch = arrays.spool_radius * motors - r[0] * c[0::2] - r[1] * c[1::2]
    if np.any(stretch <= 0.0):
        return "slack tendon"
    return "fold"


def _follow(
    model: MotionModel,
    grasp: Grasp,
    config: FloatArray,
    motors: FloatArray,
    offsets: FloatArray,
) -> tuple[int, str]:
    """Steer the POM of ``grasp`` through the targets ``start + offsets[k]`` ``(K, 3) m``
    in order, from ``config`` and ``motors`` (an equilibrium of the physical hand), by
    resolved-rate control on the finite-difference Jacobian (module docstring). Returns how
    many targets were reached before the first the hand could not follow, and what stopped
    it there (``"limit"``: all reached)."""
    ctrl = _controlled(model)
    F = model.hand.n_fingers
    centres = contact_centres(model.arrays, np.asarray(config)[None])[0]
    pairs = model.arrays.pairs
    distances = np.linalg.norm(centres[pairs[:, 0]] - centres[pairs[:, 1]], axis=-1)
    c = np.asarray(config, dtype=np.float64).copy()
    u = np.asarray(motors, dtype=np.float64).copy()
    start = _pom_position(model, grasp, c)
    for k, offset in enumerate(np.asarray(offsets, dtype=np.float64)):
        target = start + offset
        on_line = False
        last_ok = True
        for _ in range(_CORRECTIONS):
            here = _pom_position(model, grasp, c)
            err = (target - here)[ctrl]
            if float(np.max(np.abs(err))) < _ON_LINE_M:
                on_line = True
                break
            J = np.empty((len(ctrl), F))
            for i in range(F):
                du = np.zeros(F)
                du[i] = _FD_RAD
                fd = solve_with_stops(model, c, u, du, distances=distances, snap=False)
                if not fd.ok:
                    J[:, i] = 0.0
                    continue
                J[:, i] = (_pom_position(model, grasp, fd.config) - here)[ctrl] / _FD_RAD
            step = np.asarray(np.linalg.lstsq(J, err, rcond=1e-6)[0], dtype=np.float64)
            big = float(np.max(np.abs(step)))
            if big > _MAX_DU_RAD:
                step *= _MAX_DU_RAD / big
            # No snap-through: a jump off the equilibrium is not travel along the line, so
            # the line ends at the fold (the reason "fold").
            solved = solve_with_stops(model, c, u, step, distances=distances, snap=False)
            last_ok = solved.ok
            if not solved.ok:
                break
            c, u = solved.config, u + step
        if not on_line:
            here = _pom_position(model, grasp, c)
            on_line = float(np.max(np.abs((target - here)[ctrl]))) < _ON_LINE_M
        if not on_line:
            return k, _reason(model, c, u, last_ok)
    return len(offsets), "limit"


def line_travel(
    model: MotionModel,
    grasp: Grasp,
    config: FloatArray,
    motors: FloatArray,
    axis: str,
    sign: int,
    *,
    step_m: float = 1e-3,
    max_travel_m: float = 0.06,
) -> LineTravel:
    """Push the POM of ``grasp`` along palm ``axis`` (``sign`` +1/-1) from ``config`` and
    ``motors`` (an equilibrium of the physical hand) until it cannot follow the line
    (module docstring)."""
    a = AXES.index(axis)
    if a not in _controlled(model):
        return LineTravel(axis, sign, 0.0, "out of plane")
    direction = np.zeros(3)
    direction[a] = float(sign)
    n_steps = round(max_travel_m / step_m)
    offsets = direction[None, :] * (np.arange(1, n_steps + 1) * step_m)[:, None]
    reached, reason = _follow(model, grasp, config, motors, offsets)
    return LineTravel(axis, sign, reached * step_m, reason)


def trace_path(
    model: MotionModel,
    grasp: Grasp,
    config: FloatArray,
    motors: FloatArray,
    points: FloatArray,
    *,
    step_m: float = 1e-3,
) -> tuple[float, str]:
    """Trace the polyline through waypoints ``points`` ``(K, 3) m`` (relative to the POM's
    start position, the first normally the origin) with the POM of ``grasp`` on the physical
    hand, in steps of at most ``step_m`` along each segment, as :func:`line_travel` follows
    a line. Returns the fraction of the path's length traced and what stopped it
    (``"limit"``: the whole path). This is the sufficient test of whether a letter fits;
    :func:`letter_fits` is the necessary one."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    targets = [pts[0]]
    for a, b in itertools.pairwise(pts):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m - 1e-9)))
        targets += [a + (b - a) * (j / n) for j in range(1, n + 1)]
    offsets = np.stack(targets)
    reached, reason = _follow(model, grasp, config, motors, offsets)
    return reached / len(offsets), reason


def grasp_workspace(
    model: MotionModel,
    grasp: Grasp,
    config: FloatArray,
    motors: FloatArray,
    *,
    step_m: float = 1e-3,
    max_travel_m: float = 0.06,
) -> GraspWorkspace:
    """The six lines of one grasp, each from the grasp itself."""
    lines = tuple(
        line_travel(
            model, grasp, config, motors, axis, sign, step_m=step_m, max_travel_m=max_travel_m
        )
        for axis in AXES
        for sign in (1, -1)
    )
    return GraspWorkspace(lines)


def letter_fits(ws: GraspWorkspace, points: FloatArray, plane: tuple[int, int] = (0, 1)) -> bool:
    """Whether waypoints ``(K, 3) m`` (relative to the start, the POM's position) lie in the
    box the grasp's axis travels span in ``plane``: every waypoint's coordinate along each
    plane axis within ``[-travel(-), travel(+)]``. (The lines measure the box's axes, not its
    corners: a necessary condition, read as fitting.)"""
    pts = np.asarray(points, dtype=np.float64)
    for k in plane:
        axis = AXES[k]
        hi, lo = ws.travel(axis, 1), ws.travel(axis, -1)
        if np.any(pts[:, k] > hi + 1e-9) or np.any(pts[:, k] < -lo - 1e-9):
            return False
    return True


def trace_letters(
    hand: HandModel, grasps: list[Grasp], paths: list[FloatArray], *, step_m: float = 1e-3
) -> list[bool]:
    """For each closed grasp of ``hand`` (:func:`close_grasps`), whether the physical hand
    traces every path of ``paths`` (each ``(K, 3) m`` from the POM's start, as ``plan``
    writes a letter) in full, each from the grasp itself (:func:`trace_path`)."""
    out = []
    for g in grasps:
        assert g.motors is not None
        assert g.contacts is not None
        real = MotionModel(hand.with_contacts(np.asarray(g.contacts)), backend="numpy")
        out.append(
            all(
                trace_path(real, g, g.config, g.motors, p, step_m=step_m)[1] == "limit"
                for p in paths
            )
        )
    return out


def measure_workspace(
    hand: HandModel,
    obj: GraspObject,
    n_grasps: int,
    rng: np.random.Generator,
    *,
    squeeze_tension: float,
    step_m: float = 1e-3,
    max_travel_m: float = 0.06,
) -> tuple[list[Grasp], list[GraspWorkspace], dict[str, Any]]:
    """Close ``hand`` on ``obj`` ``n_grasps`` times (fresh grasps, the nominal hand) and
    measure each grasp's six lines. Returns the grasps, their workspaces and a JSON-able
    summary: ``span_mm`` (per axis, the median over grasps of travel(+) + travel(-)),
    ``travel_mm`` (per direction: median, p90, max) and ``stopped_by`` (per direction, how
    many lines each reason ended)."""
    if n_grasps < 1:
        from underhand_cli.errors import UsageError

        raise UsageError(f"--grasps must be at least 1, found {n_grasps}")
    model = MotionModel(hand, backend="numpy")
    grasps = close_grasps(model, obj, n_grasps, rng, squeeze_tension=squeeze_tension)
    spaces = []
    for g in grasps:
        real = MotionModel(hand.with_contacts(np.asarray(g.contacts)), backend="numpy")
        assert g.motors is not None
        spaces.append(
            grasp_workspace(real, g, g.config, g.motors, step_m=step_m, max_travel_m=max_travel_m)
        )
    travel: dict[str, dict[str, float]] = {}
    stopped: dict[str, dict[str, int]] = {}
    for axis in AXES:
        for sign in (1, -1):
            key = f"{axis}{'+' if sign > 0 else '-'}"
            values = np.array([w.travel(axis, sign) for w in spaces]) * 1e3
            travel[key] = {
                "median": round(float(np.median(values)), 2),
                "p90": round(float(np.percentile(values, 90)), 2),
                "max": round(float(np.max(values)), 2),
            }
            reasons = [
                next(t.reason for t in w.lines if t.axis == axis and t.sign == sign) for w in spaces
            ]
            stopped[key] = {r: reasons.count(r) for r in REASONS if r in reasons}
    span = {axis: round(float(np.median([w.span(axis) for w in spaces])) * 1e3, 2) for axis in AXES}
    summary: dict[str, Any] = {
        "hand": hand.name,
        "object": obj.to_dict(),
        "grasps": n_grasps,
        "squeeze_tension_N": squeeze_tension,
        "step_mm": step_m * 1e3,
        "max_travel_mm": max_travel_m * 1e3,
        "span_mm": span,
        "travel_mm": travel,
        "stopped_by": stopped,
    }
    return grasps, spaces, summary
