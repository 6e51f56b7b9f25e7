"""Exceptions raised by kdgc.

Every error derives from :class:`KdgcError`, carries the data that caused it as
attributes, and says in its message how to fix the problem.
"""

from __future__ import annotations

from collections.abc import Sequence


class KdgcError(Exception):
    """Base class of every error kdgc raises."""


class KdgcWarning(UserWarning):
    """Base class of kdgc's warnings: a run or a setting that works but is likely to go
    wrong (gains outside the stable region for the arm and contact, a force reference
    the law cannot follow, a run that exceeded the effort limits)."""


class URDFError(KdgcError):
    """A URDF file is missing, unreadable or malformed.

    Attributes:
        path: the file that was asked for.
        reason: why it could not be used.
    """

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot load URDF '{self.path}': {reason}")


class UnknownFrameError(KdgcError):
    """A frame (or joint) name is not in the model.

    Attributes:
        name: the name that was asked for.
        valid: the names that exist.
    """

    def __init__(self, name: str, valid: Sequence[str], kind: str = "frame"):
        self.name = name
        self.valid = list(valid)
        super().__init__(
            f"unknown {kind} '{name}'; valid {kind}s are: {', '.join(self.valid)}"
        )


class ShapeError(KdgcError, ValueError):
    """An array argument has the wrong shape (or is None).

    Attributes:
        name: the argument.
        expected: the expected shape.
        got: the shape received, or None when the argument was None.
    """

    def __init__(self, name: str, expected: tuple, got: tuple | None, hint: str = "",
                 message: str | None = None):
        self.name = name
        self.expected = tuple(expected)
        self.got = None if got is None else tuple(got)
        if message is None:
            if self.got is None:
                message = f"'{name}' is None (got None), expected an array of shape {self.expected}"
            else:
                message = f"'{name}' has shape {self.got}, expected shape {self.expected}"
        super().__init__(message + (f"; {hint}" if hint else ""))


class NonFiniteError(KdgcError, ValueError):
    """An input contains NaN or infinity.

    Attributes:
        name: the argument.
        indices: flat indices of the non-finite entries.
    """

    def __init__(self, name: str, indices: Sequence[int]):
        self.name = name
        self.indices = list(indices)
        super().__init__(
            f"'{name}' contains NaN or inf at index {self.indices}; "
            "check where this value comes from (sensor, state estimate, reference, "
            "parameters)"
        )


class SingularConfiguration(KdgcError):
    """A Jacobian (or the matrix A~ of eq. 27) lost rank.

    Attributes:
        sigma_min: smallest singular value.
        sigma_max: largest singular value.
        what: which matrix.
    """

    def __init__(self, sigma_min: float, sigma_max: float, what: str = "J", hint: str = ""):
        self.sigma_min = float(sigma_min)
        self.sigma_max = float(sigma_max)
        self.what = what
        msg = (
            f"{what} is singular: sigma_min = {self.sigma_min:.3e}, sigma_max = "
            f"{self.sigma_max:.3e} (ratio {self.sigma_min / max(self.sigma_max, 1e-300):.3e}); "
        )
        msg += hint or (
            "move away from the singular configuration, or choose a task with fewer "
            "coordinates"
        )
        super().__init__(msg)


class SurfaceMismatch(KdgcError, ValueError):
    """A constraint surface does not fit the task (wrong dimension, zero gradient, ...)."""


class ConfigurationError(KdgcError, ValueError):
    """An invalid setting (task kind, gain, robot name, reference, ...)."""


class ConcurrentCallError(KdgcError, RuntimeError):
    """A controller was called while another thread was inside a call of the same
    controller. One controller is one control loop: its state (integrators, force
    estimates, Pinocchio data) advances with each call, so two threads calling it at once
    would interleave two loops' steps. The second call is refused, the first one is not
    disturbed; give each thread its own controller (``copy.deepcopy(ctrl)``)."""


class UnnormalizedConfiguration(ConfigurationError):
    """A configuration q is not on the joints' manifolds: the (cos θ, sin θ) pair of a
    continuous joint (or the quaternion of a spherical/floating joint) is not a unit vector.

    Attributes:
        name: the argument.
        joints: joint name → squared norm of its unit-vector part.
    """

    def __init__(self, name: str, joints: dict, hint: str = ""):
        self.name = name
        self.joints = dict(joints)
        items = ", ".join(f"'{j}' (squared norm {n2:.6g})" for j, n2 in self.joints.items())
        super().__init__(
            f"'{name}' is not a valid configuration: the unit-vector coordinates of joint(s) "
            f"{items} must have a squared norm of 1 (a continuous joint at angle θ is stored "
            "as (cos θ, sin θ))" + (f"; {hint}" if hint else "")
        )


class ModelMismatch(ConfigurationError):
    """A simulator's model of the arm (e.g. MuJoCo's) does not have the dynamics of the
    robot's Pinocchio model (M(q), h(q, v) compared at start-up)."""


class SimulationDiverged(KdgcError):
    """The simulated state became non-finite.

    Attributes:
        t: time of the last finite sample [s].
        result: the :class:`kdgc.SimulationResult` of the run up to t (for plotting),
            where :func:`kdgc.simulate` could build it, else None.
    """

    def __init__(self, t: float, detail: str = "", cause: str = ""):
        self.t = float(t)
        self.result = None  # the run up to t, set by kdgc.simulate
        fix = cause or "reduce the gains or the contact stiffness, or increase 'substeps'"
        super().__init__(
            f"simulation diverged at t = {self.t:.4f} s{': ' + detail if detail else ''}; {fix}"
        )


class CheckFailed(KdgcError):
    """A self-check of an identity of the paper (eqs. 3-8, ...) failed.

    Attributes:
        residuals: name → residual of every identity checked.
    """

    def __init__(self, failed: dict, residuals: dict, tol: float):
        self.residuals = dict(residuals)
        items = ", ".join(f"{k} = {v:.2e}" for k, v in failed.items())
        super().__init__(
            f"identities violated beyond {tol:.1e}: {items}; the input Jacobian is "
            "probably ill-conditioned or not of full row rank"
        )
