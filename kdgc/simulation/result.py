"""The result of a closed-loop simulation (:func:`kdgc.simulate`): arrays sampled at
the control rate, the diagnostics, the run's description; saved to and loaded from
``.npz``."""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kdgc.errors import KdgcError
from kdgc.robot import Robot
from kdgc.simulation.report import health_report


@dataclass(eq=False, repr=False)
class SimulationResult:
    """Arrays sampled at the control rate, t = 0, dt, …, duration.

    Attributes:
        t: time (T,) [s].
        q: configuration (T, nq) [rad]; v: joint velocity (T, n) [rad/s].
        tau: commanded torque (T, n) [N m], held over the following period.
        p: tip position (T, d) [m], world; pdot: task velocity (T, m).
        f: force the robot applies, task coordinates (T, m) [N; N m].
        R: tip rotation (T, 3, 3) for the "pose" task, else None.
        energy: kinetic + potential energy (T,) [J].
        diagnostics: name → (T, ...) array of the controller's per-step
            diagnostics (errors, null velocities, conditioning, ...).
        meta: run description and metrics (JSON-serialisable).
        robot: the simulated :class:`Robot` (not saved to npz).
        effort_limit: the joint effort limits (n,) [N m] the health report judges |τ|
            by (inf or 0: no limit), saved to npz; None: the robot's (``simulate`` copies
            the robot's here, so a loaded run keeps them).
        surface: the contact surface, or None (not saved to npz).
        reference: the position reference of the controller, or None (not saved).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    f: np.ndarray
    energy: np.ndarray
    R: np.ndarray | None = None
    diagnostics: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    robot: Robot | None = field(default=None, repr=False)
    surface: object = field(default=None, repr=False)
    reference: object = field(default=None, repr=False)
    effort_limit: np.ndarray | None = field(default=None, repr=False)

    _ARRAYS = ("t", "q", "v", "tau", "p", "pdot", "f", "energy", "R")

    def __repr__(self):
        robot = self.meta.get("robot") or getattr(self.robot, "name", "?")
        n = len(self.t)
        span = f"t = 0 to {self.t[-1]:g} s" if n else "no samples"
        try:
            dt = self.dt
        except KdgcError:
            dt = float("nan")
        return (f"SimulationResult({robot!r}, task={self.meta.get('task')!r}, {n} samples, "
                f"{span}, dt = {dt:g} s, "
                f"{len(self.diagnostics)} diagnostics)")

    def save(self, path) -> Path:
        """Write the result to an ``.npz`` file (diagnostics as ``diag_*``, meta as JSON).

        Args:
            path: the file to write (str or pathlib.Path); its folder is created.

        Raises:
            KdgcError: ``path`` is not a str or a path.
        """
        if not isinstance(path, str | os.PathLike):
            raise KdgcError(f"save needs a file path (str or pathlib.Path), got "
                            f"{type(path).__name__}")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}
        arrays.update({f"diag_{k}": v for k, v in self.diagnostics.items()})
        limits = self.effort_limit
        if limits is None and self.robot is not None:
            limits = self.robot.effort_limit
        if limits is not None:  # the report's effort check needs them (no robot is saved)
            arrays["effort_limit"] = np.asarray(limits, dtype=float)
        arrays["meta"] = np.array(json.dumps(self.meta))
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, path) -> SimulationResult:
        """Read a result written by :meth:`save`.

        Raises:
            KdgcError: no file at ``path``, or not an ``.npz`` written by :meth:`save`.
        """
        if not isinstance(path, str | os.PathLike):
            raise KdgcError(f"SimulationResult.load needs a path (str or pathlib.Path) of an "
                            f".npz file written by SimulationResult.save, got "
                            f"{type(path).__name__}")
        path = Path(path)
        fix = "give the path of an .npz file written by SimulationResult.save"
        if not path.exists():
            raise KdgcError(f"no simulation result at '{path}' (no such file); {fix}")
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            # (numpy's advice to load a non-array file with allow_pickle=True is not ours)
            why = "it is neither an .npz nor an .npy file" if "pickle" in str(exc) else exc
            raise KdgcError(f"'{path}' is not a simulation result: numpy cannot read it as an "
                            f".npz archive ({why}); {fix}") from exc
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise KdgcError(f"'{path}' holds a single {type(z).__name__}, not a simulation "
                            f"result (an .npz written by SimulationResult.save); {fix}")
        with z:
            missing = [k for k in cls._ARRAYS if k != "R" and k not in z.files]
            if missing:
                raise KdgcError(f"'{path}' is not a simulation result: the arrays "
                                f"{', '.join(missing)} are missing; {fix}")
            try:
                kw = {k: z[k] for k in cls._ARRAYS if k in z.files}
                if "effort_limit" in z.files:  # (files of earlier versions have none)
                    kw["effort_limit"] = z["effort_limit"]
                diag = {k[5:]: z[k] for k in z.files if k.startswith("diag_")}
                meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            except (OSError, ValueError, EOFError, zipfile.BadZipFile,
                    zlib.error) as exc:  # truncated or corrupt member, bad JSON
                raise KdgcError(f"'{path}' is damaged or not a simulation result: {exc}; "
                                f"{fix}") from exc
        if not isinstance(meta, dict):
            raise KdgcError(f"'{path}' is not a simulation result: its 'meta' is not a JSON "
                            f"object; {fix}")
        lim = kw.get("effort_limit")
        n = kw["tau"].shape[1] if kw["tau"].ndim == 2 else None
        if lim is not None and (lim.shape != (n,) or np.isnan(lim).any()
                                or (lim < 0).any()):
            raise KdgcError(f"'{path}' is damaged: its effort_limit has shape {lim.shape} "
                            f"(expected ({n},), one limit >= 0 [N m] per joint, inf for "
                            f"none) or NaN or negative entries; {fix}")
        return cls(**kw, diagnostics=diag, meta=meta)

    @property
    def dt(self) -> float:
        """Control period [s]: ``meta["dt"]`` (what the run was simulated at), else the
        spacing of the first two samples.

        Raises:
            KdgcError: neither is known (a result with fewer than two samples and no
                ``meta["dt"]``).
        """
        dt = self.meta.get("dt") if isinstance(self.meta, dict) else None
        if isinstance(dt, int | float) and not isinstance(dt, bool) and np.isfinite(dt) \
                and dt > 0:
            return float(dt)
        if len(self.t) < 2:
            raise KdgcError(
                f"this SimulationResult has {len(self.t)} sample(s) and no meta['dt']: its "
                f"control period is unknown; a result of kdgc.simulate records it in "
                f"meta['dt'] (give meta={{'dt': ...}} [s] to a result built by hand)")
        return float(self.t[1] - self.t[0])

    def report(self, bounds: dict | None = None, window: float = 0.1):
        """The run's health report (:func:`kdgc.simulation.report.health_report`): ``.ok``,
        ``.flags`` (names of the values out of bounds), ``.values`` [SI units] and
        ``.bounds``; ``print`` shows it as a table.

        Args:
            bounds: name → bound overriding a default (None: do not check that value).
            window: the settling window [s]: start-up time excluded from the tracking
                errors' ``*_max`` values (the effort and the force are judged from t = 0).
        """
        return health_report(self, bounds=bounds, window=window)
