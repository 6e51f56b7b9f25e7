"""A surface task from free space, as one object (docs/surface_tasks.md).

:class:`SurfaceTask` gives a controller its position, force and orientation references
and its phase: it **approaches** the surface along the normal at the pattern's start
(:class:`Approach`: a guarded move, the :class:`~kdgc.ContactLoss` policy's velocity loop,
until the force along E_F crosses a threshold), **presses** (the force ramped up from the
first contact, whenever it happens), runs the **pattern** (a :class:`~kdgc.SurfacePath`,
and for the "pose" task the tool's axis along the normal), then **retracts**
(:class:`Retract`: the force ramped down, then the tip moved away along the normal) and
is **done**. ``HybridController(robot, surface, task=task)`` and
``ImpedanceController(robot, surface, task=task)`` run it; the compiled step evaluates it
natively (no Python call per step; :mod:`kdgc.control._task_kernel`, the same functions
as the numpy step's), on a :class:`~kdgc.Plane`, :class:`~kdgc.Sphere` or
:class:`~kdgc.Cylinder`.

The switch to the press is an event (the first contact), so the task has a state, kept
in the controller's (``ctrl.task_state``, zeroed by ``reset()``): the first step's time,
tip position and attitude, and the first contact's time t_c and tip position p_c; the
press, the pattern and the retract are evaluated at times shifted by t_c.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_number
from kdgc.control import _task_kernel as TK
from kdgc.control.patterns import RAMP, Pattern, SurfacePath, SurfacePose
from kdgc.control.policies import ContactLoss
from kdgc.control.references import Quintic
from kdgc.errors import ConfigurationError
from kdgc.surfaces import Cylinder, Plane, Sphere, Surface

PHASES = TK.PHASES
#: the phase codes of ``diagnostics["phase"]``
APPROACH, PRESS, PATTERN, RETRACT, DONE = (int(x) for x in (TK.APPROACH, TK.PRESS,
                                                             TK.PATTERN, TK.RETRACT, TK.DONE))


@dataclass(frozen=True)
class Approach:
    """The guarded move onto the surface: along the normal at the pattern's start, at a set
    speed, until the force along E_F crosses a threshold.

    The hybrid law runs it as its :class:`~kdgc.ContactLoss` policy (``policy``): out of
    contact along E_F the force loop is off and the velocity loop r̈_F = K_v (v − ṙ_F)
    drives the tip at v = ``speed`` into the material, while the motion-controlled
    directions hold it on the normal through the pattern's start (the first contact is
    where the force along E_F first exceeds ``threshold``). The impedance law moves its
    virtual point along that normal at ``speed`` instead. Over the first ``align`` seconds
    the reference turns smoothly (quintic) from the tip's start pose onto that line and,
    for the "pose" task, onto the tool's attitude along the normal, so the run starts with
    no step in the references wherever the tip is.

    The impact is set by the speed: about (D + √(K m)) v against a spring-damper surface
    (K [N/m], D [N s/m], m the arm's effective mass along the normal [kg]).

    Attributes:
        speed: v [m/s] > 0, toward the surface.
        threshold: f_th [N] > 0: contact is the force along E_F above it.
        gain: K_v [1/s] > 0 of the velocity loop (default 200, four times
            ContactLoss's: after the impact the force loop swings the tip back, and the
            velocity loop must catch it before it leaves the surface; at 50 1/s the Panda
            left the ball for 16 ms after landing at 1 cm/s, at 200 it stays on:
            docs/surface_tasks.md §2).
        align: T_a [s] >= 0, the time the references take to turn from the start pose onto
            the approach line and the normal (0: at once).
    """

    speed: float = 0.01
    threshold: float = 1.0
    gain: float = 200.0
    align: float = 0.5

    def __post_init__(self):
        for name, what in (("speed", "[m/s] (toward the surface)"),
                           ("threshold", "[N] (the force along E_F that is contact)"),
                           ("gain", "[1/s] (the approach's velocity loop)")):
            object.__setattr__(self, name, as_number(getattr(self, name), f"Approach.{name}",
                                                   what))
        object.__setattr__(self, "align", as_number(
            self.align, "Approach.align", "[s] (the time to turn onto the approach line)",
            positive=False))

    @property
    def policy(self) -> ContactLoss:
        """The hybrid law's contact-loss policy of this approach."""
        return ContactLoss(threshold=self.threshold, approach_speed=self.speed, gain=self.gain)


@dataclass(frozen=True)
class Retract:
    """Leaving the surface after the pattern: the force ramped down to the approach's
    threshold over the task's ``ramp``, then the tip moved away along the normal by
    ``distance`` at ``speed`` (the speed ramped up and down over ``ramp`` seconds with the
    quintic smoothstep, as a :class:`~kdgc.SurfacePath`'s: it takes distance/speed + ramp).

    The hybrid law moves it with its approach's velocity loop, driven away from the
    surface; the impedance law moves its virtual point.

    Attributes:
        distance: d [m] > 0, from the surface along the normal.
        speed: V [m/s] > 0.
        ramp: T_r [s] > 0 of the speed's ramps (at most distance/speed).
    """

    distance: float = 0.02
    speed: float = 0.01
    ramp: float = 0.2

    def __post_init__(self):
        for name, what in (("distance", "[m] (away from the surface)"), ("speed", "[m/s]"),
                           ("ramp", "[s] (the time of the speed's ramps)")):
            object.__setattr__(self, name, as_number(getattr(self, name), f"Retract.{name}",
                                                   what))
        if self.distance < self.speed * self.ramp:
            raise ConfigurationError(
                f"Retract: a distance of {self.distance:g} m is shorter than its ramps take at "
                f"{self.speed:g} m/s (speed x ramp = {self.speed * self.ramp:g} m); give "
                f"ramp <= {self.distance / self.speed:g} s or a longer distance")

    @property
    def duration(self) -> float:
        """The motion's time [s]: distance/speed + ramp."""
        return self.distance / self.speed + self.ramp

    def _block(self) -> np.ndarray:
        """The pattern kernel's timing block of the motion (V, T_r, t0 = 0, L, T)."""
        return np.array([0.0, 0.0, self.speed, self.ramp, 0.0, self.distance, self.duration])


@dataclass(frozen=True, eq=False)
class SurfaceTask:
    """A pattern on a surface run from free space: approach, press, pattern, retract, done
    (docs/surface_tasks.md).

    ``HybridController(robot, surface, task=task)`` (or ``ImpedanceController``) takes its
    position, force and orientation references from it. The phases, with t_c the first
    contact (the step where the force along E_F first exceeds ``approach.threshold``) and
    t₀ the first step:

    * **approach** (t < t_c): along the surface normal at the pattern's start point p_s
      (:class:`Approach`); the landing point is p_s, reached along its normal;
    * **press** (t_c ≤ t < t_p): the force ramped (quintic) from the threshold to
      ``force`` over ``ramp``, at p_s; t_p = max(t_c + ramp, t₀ + approach.align);
    * **pattern** (t_p ≤ t < t_r): the :class:`~kdgc.SurfacePath` of ``pattern`` from p_s,
      at ``speed``, evaluated at t − t_p, t_r = t_p + its duration; for the "pose" task
      the tool's axis along the normal (:class:`~kdgc.SurfacePose`);
    * **retract** (t_r ≤ t < t_d): the force ramped down to the threshold over ``ramp``,
      then the tip moved away along the normal (:class:`Retract`);
    * **done** (t ≥ t_d): held there, no force.

    Args:
        surface: a :class:`~kdgc.Plane`, :class:`~kdgc.Sphere` or :class:`~kdgc.Cylinder`
            (the compiled step runs the task natively on these).
        pattern: a :class:`~kdgc.Line`, ``Polyline``, ``Raster``, ``Circle`` or ``Spiral``
            in surface coordinates (u, v) [m].
        origin: the chart's origin (3,) [m], world frame, projected onto the surface: the
            point of (u, v) = (0, 0) (e.g. the tip's start: the pattern is then drawn from
            below it); required. The pattern's start point p_s is the pattern's first point.
        force: F [N] > the approach's threshold, along the normal into the material.
        speed: V [m/s] > 0 along the pattern.
        approach: an :class:`Approach`.
        retract: a :class:`Retract`.
        ramp: T_f [s] > 0, the time of the force's ramps (up at the press, down at the
            retract).
        axis: the chart's u axis (3,) at the origin (:class:`~kdgc.SurfacePath`), or None.
        rotation: for the "pose" task, the tip's rotation (3, 3) (world from tip) at the
            pattern's start, which it keeps relative to the surface frame; None (default):
            the tool's axis (the tip's z) along the normal, turned there from its attitude
            at the first step by the smallest rotation (its spin about the axis kept).
        speed_ramp: the pattern's speed ramps [s] (:class:`~kdgc.SurfacePath`'s ``ramp``).

    Attributes:
        path: the pattern's :class:`~kdgc.SurfacePath` (t0 = 0: evaluated at t − t_p).
        start: p_s (3,) [m]; start_frame: the surface frame F_s (3, 3) there (its z the
            normal n_s into the material).
        duration: from the first contact to done [s] (:meth:`expected_duration` adds the
            approach).

    Raises:
        ConfigurationError: a bad value, or a surface the task does not run on.
    """

    surface: Surface
    pattern: Pattern
    origin: np.ndarray | None = None
    force: float = 10.0
    speed: float = 0.05
    approach: Approach = Approach()
    retract: Retract = Retract()
    ramp: float = 0.1
    axis: np.ndarray | None = None
    rotation: np.ndarray | None = None
    speed_ramp: float = RAMP

    def __post_init__(self):
        surf = self.surface
        if type(surf) not in (Plane, Sphere, Cylinder):
            raise ConfigurationError(
                f"SurfaceTask: 'surface' must be a kdgc.Plane, Sphere or Cylinder (the "
                f"compiled step runs the task natively on these), got {type(surf).__name__}; "
                "on another surface give the controller a SurfacePath and a force reference")
        if not isinstance(self.approach, Approach):
            raise ConfigurationError(f"SurfaceTask: 'approach' must be a kdgc.Approach, got "
                                     f"{type(self.approach).__name__}")
        if not isinstance(self.retract, Retract):
            raise ConfigurationError(f"SurfaceTask: 'retract' must be a kdgc.Retract, got "
                                     f"{type(self.retract).__name__}")
        if self.origin is None:
            raise ConfigurationError(
                "SurfaceTask needs origin=(x, y, z) [m], world frame: the point the pattern is "
                "drawn from (projected onto the surface: (u, v) = (0, 0)), e.g. the tip's start "
                "position robot.tip_placement(q0).translation")
        force = as_number(self.force, "force", "[N] (along the normal into the material)")
        if not force > self.approach.threshold:
            raise ConfigurationError(
                f"SurfaceTask: the force {force:g} N is not above the approach's contact "
                f"threshold {self.approach.threshold:g} N (the press ramps from the threshold "
                "up to it); give a larger force or kdgc.Approach(threshold=...) below it")
        ramp = as_number(self.ramp, "ramp", "[s] (the force's ramps)")
        path = SurfacePath(surf, self.pattern, self.speed, self.origin, axis=self.axis,
                           ramp=self.speed_ramp, t0=0.0)
        F_s = path.frame(0.0)[0].copy()
        R = None
        if self.rotation is not None:
            R = as_array(self.rotation, (3, 3), "rotation").copy()
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
                raise ConfigurationError("SurfaceTask: 'rotation' must be a rotation matrix "
                                         "(orthonormal, det +1), world from tip, or None "
                                         "(the tool's axis along the normal)")
            R.flags.writeable = False
        p_s = path(0.0)[0].copy()
        for a in (p_s, F_s):
            a.flags.writeable = False
        for name, value in (("force", force), ("ramp", ramp), ("speed", path.speed),
                            ("speed_ramp", path.ramp), ("origin", path.origin),
                            ("axis", path.axis), ("rotation", R), ("path", path),
                            ("start", p_s), ("start_frame", F_s)):
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------------ timing
    @property
    def normal(self) -> np.ndarray:
        """n_s (3,): the surface normal into the material at the pattern's start."""
        return self.start_frame[:, 2].copy()

    @property
    def duration(self) -> float:
        """From the first contact to done [s]: the press's ramp, the pattern, the force's
        ramp down and the retract's motion (the alignment over by then)."""
        return self.ramp + self.path.duration + self.ramp + self.retract.duration

    def expected_duration(self, gap: float) -> float:
        """The run's length [s] from a start ``gap`` [m] from the surface along the
        normal: the approach at its speed (gap/speed, and 1/gain for its velocity loop to
        reach it), then :attr:`duration` (the pattern not before the alignment's end)."""
        gap = as_number(gap, "gap", "[m] (the start's distance from the surface)",
                      positive=False)
        a = self.approach
        t_c = gap / a.speed + 1.0 / a.gain
        return max(t_c + self.ramp, a.align) + self.path.duration + self.ramp \
            + self.retract.duration

    def start_pose(self, gap: float = 0.02) -> pin.SE3:
        """The tip's placement ``gap`` [m] from the pattern's start along the normal, on the
        material's outside, its axis along the normal (the surface frame F_s, or the fixed
        ``rotation``): a start for :func:`kdgc.ik.solve_pose`."""
        gap = as_number(gap, "gap", "[m] (the start's distance from the surface)",
                      positive=False)
        R = self.start_frame if self.rotation is None else self.rotation
        return pin.SE3(np.array(R), self.start - gap * self.normal)

    # ------------------------------------------------------------------ the controller's
    def nominal_position(self, pose: bool):
        """The position (or "pose") reference of the task as if the contact were made at
        t = 0 at the pattern's start: the pattern from t = ramp. What the stability model
        and the pre-flight check judge (``ctrl.position``); the step runs the task itself."""
        path = SurfacePath(self.surface, self.pattern, self.speed, self.origin, axis=self.axis,
                           ramp=self.speed_ramp, t0=self.ramp)
        if not pose:
            return path
        R = self.rotation if self.rotation is not None else self.start_frame
        return SurfacePose(path, R)

    def nominal_force(self):
        """The force reference (1,) [N] along E_F as if the contact were made at t = 0: the
        press's ramp from the threshold (``ctrl.force``)."""
        return Quintic([self.approach.threshold], [self.force], self.ramp)

    def block(self, law: str, depth: float = 0.0) -> np.ndarray:
        """The task's float block for the step (kdgc.control._task_kernel), for the law
        "hybrid" or "impedance" (``depth``: δ [m], the impedance law's virtual depth for the
        force)."""
        T = np.zeros(9) if self.rotation is None else (self.start_frame.T @ self.rotation)
        a = self.approach
        return np.r_[1.0 if law == "impedance" else 0.0, self.force, a.threshold, a.speed,
                     self.ramp, a.align, depth, 0.0 if self.rotation is None else 1.0,
                     np.ravel(T), self.start, self.start_frame.ravel(), self.retract._block(),
                     self.path._par]

    def phase_times(self, state) -> dict:
        """The phase change times [s] of a task state (``ctrl.task_state``'s array):
        ``{"approach": t₀, "press": t_c, "pattern": t_p, "retract": t_r, "done": t_d}``,
        None for those not known yet (before the first step, the first contact)."""
        S = np.asarray(state, dtype=float)
        out = dict.fromkeys(PHASES)
        if S[TK.S_SET] > 0.5:
            out["approach"] = float(S[TK.S_T0])
        if S[TK.S_CONTACT] > 0.5:
            t_c = float(S[TK.S_TC])
            t_p = max(t_c + self.ramp, float(S[TK.S_T0]) + self.approach.align)
            t_r = t_p + self.path.duration
            out.update(press=t_c, pattern=t_p, retract=t_r,
                       done=t_r + self.ramp + self.retract.duration)
        return out
