"""Checks :func:`kdgc.simulate` runs before a run starts: what would make it go wrong.

* the controller's surface against the contact's: a normal flipped against the
  contact's (E_F pointing out of the material) is refused;
* the force reference against a one-sided contact: a reference that pulls (a
  negative force along E_F, into free space) is refused, and a task-coordinate
  reference with a tangential component, which the hybrid law drops (it controls
  the force along E_F only), is a warning;
* the gains against the arm and the contact: a loop outside the stable region of
  the stability model (:mod:`kdgc.control.stability`), judged along the position reference
  followed from the run's q0 (not robot.q0), is a warning with its margin and the gains
  ``fit`` would pick; a configuration there at which the tip cannot move along E_F (a
  singular one) is a warning that the loops are not checked.

Warnings are :class:`kdgc.KdgcWarning`; errors are :class:`kdgc.ConfigurationError`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from kdgc.control.references import evaluate
from kdgc.dynamics import task_split
from kdgc.errors import ConfigurationError, KdgcError, KdgcWarning, SingularConfiguration
from kdgc.simulation.contact import SpringDamperContact


def _is_kdgc_controller(controller) -> bool:
    from kdgc.control.controllers import _KDGCController

    return isinstance(controller, _KDGCController)


def check(robot, controller, contact, q0, sensor=None):
    """Run the checks of the module docstring on a run about to start at q0.

    Returns:
        the stability verdict (:class:`Verdict`) of the run, for
        :func:`divergence_cause`, or None where the checks do not apply.

    Raises:
        ConfigurationError: a flipped surface, a pulling force reference.
    Warns:
        KdgcWarning: a tangential force reference the law drops; gains outside the
            stable region.
    """
    if not _is_kdgc_controller(controller) or type(contact) is not SpringDamperContact:
        return None
    surf = controller.surface
    if surf is None:
        return None
    s = robot.compute(q0, np.zeros(robot.nv))
    _check_surfaces(surf, contact.surface, s)
    if getattr(controller, "force", None) is not None:
        _check_force_reference(controller, s)
    verdict = _verdict(controller, contact, sensor, q0)
    if verdict is None:
        return None
    rep = verdict.report
    if not rep.stable:
        suggestion = (f"the gains fit would pick: {verdict.gains!r}" if verdict.gains is not None
                      else f"no gains fit: {verdict.fit_error}")
        warnings.warn(
            f"the {rep.limiting} loop is unstable for this arm and contact (spectral radius "
            f"{rep.spectral_radius[rep.limiting]:.4f} > 1, least damping ratio "
            f"{rep.damping_ratio[rep.limiting]:+.3f}; effective mass along E_F "
            f"{rep.effective_mass[0]:.3g}-{rep.effective_mass[1]:.3g} kg against "
            f"{rep.stiffness:g} N/m at dt = {rep.dt:g} s, delay {rep.delay}{_where(rep)}); "
            f"{suggestion}; "
            "kdgc.control.stability.analyse gives the same verdict for a real robot",
            KdgcWarning, stacklevel=3)
    return verdict


def _where(rep) -> str:
    """Where along the run the force loop's margin is least, for a message."""
    if rep.limiting != "force" or rep.limiting_mass is None:
        return ""
    when = "" if rep.limiting_time is None else f" at t = {rep.limiting_time:.3g} s"
    return f"; least damped at m_F = {rep.limiting_mass:.3g} kg{when} of the nominal path"


def _check_surfaces(surf, env, s) -> None:
    """The controller's E_F and the contact's normal point the same way at the tip."""
    if env is surf:
        return
    try:
        E_c, E_e = task_split(surf, s).E_F, task_split(env, s).E_F
    except KdgcError:
        return  # the surfaces do not fit at this point: nothing to compare
    if E_c.shape != E_e.shape:
        return
    dots = np.einsum("ij,ij->j", E_c, E_e)
    if np.any(dots < -0.5):
        raise ConfigurationError(
            f"the controller's surface {surf!r} pushes along E_F = {E_c[:, 0].round(3).tolist()} "
            f"at the tip, but the contact's material is on the other side (its normal "
            f"{E_e[:, 0].round(3).tolist()}): the controller's normal is flipped; build its "
            "surface with the normal pointing into the material (as the contact's)")


def _check_force_reference(controller, s) -> None:
    """A one-sided contact can only be pushed; the law uses only the E_F part."""
    ref = controller.force
    ts = task_split(controller.surface, s)
    from kdgc.control.stability import _span

    times = np.linspace(0.0, _span(ref), 9)
    for t in times:
        val = evaluate(ref, float(t), None, "force reference")[0]
        if val.shape[0] == ts.k:
            along, tangential = val, 0.0
        else:
            along = ts.E_F.T @ val
            tangential = float(np.linalg.norm(val - ts.E_F @ along))
        if np.any(along < 0.0):
            raise ConfigurationError(
                f"the force reference pulls: {along.round(3).tolist()} N along E_F at "
                f"t = {t:g} s, but the contact is one-sided (the robot can only push on it); "
                "give a positive force along E_F, the direction into the material")
        if tangential > 1e-9 * max(1.0, float(np.abs(val).max())):
            warnings.warn(
                f"the force reference has a tangential component of {tangential:.3g} N at "
                f"t = {t:g} s that the hybrid law drops (it controls the force along E_F "
                f"only, E_F = {ts.E_F[:, 0].round(3).tolist()} at the start); give the force "
                f"along E_F, shape ({ts.k},)", KdgcWarning, stacklevel=4)
            return


@dataclass(frozen=True)
class Verdict:
    """The stability model's verdict on a run: its report and, where a loop is unstable,
    the gains ``fit`` picks (or why it cannot)."""

    report: object
    gains: object = None
    fit_error: str | None = None


def _verdict(controller, contact, sensor, q0) -> Verdict | None:
    """The verdict over the run's nominal path from its q0 (the tip on the position
    reference, the null motion the null objective's: :func:`kdgc.control.stability.
    nominal_path`; None, with a warning, where a configuration on it is singular)."""
    from kdgc.control import stability
    from kdgc.simulation.sensing import ForceSensor

    delay = sensor.delay_steps if isinstance(sensor, ForceSensor) else 0
    try:  # over the run's nominal path: where the null motion takes the arm
        times, Q = stability.nominal_path(controller, q_start=q0)
        rep = stability.analyse_controller(controller, contact, delay=delay, configurations=Q,
                                           times=times)
    except SingularConfiguration as exc:
        warnings.warn(
            f"the stability of the run's loops is not checked: {exc}", KdgcWarning,
            stacklevel=4)
        return None
    if rep.stable:
        return Verdict(rep)
    ff = controller.force_filter
    try:
        fit = type(controller.law_gains).fit
        return Verdict(rep, fit(controller.robot, controller.surface, contact,
                                dt=controller.dt, delay=delay, configurations=Q,
                                force_filter=None if ff is None else ff.cutoff))
    except KdgcError as exc:
        return Verdict(rep, fit_error=str(exc))


def divergence_cause(verdict: Verdict | None) -> str:
    """What the stability model said about a run that diverged (its verdict from
    :func:`check`): the unstable loop and the gains fit suggests, or the generic advice
    where the model finds it stable or does not apply."""
    generic = "reduce the gains or the contact stiffness, or increase 'substeps'"
    if verdict is None:
        return generic
    rep = verdict.report
    if rep.stable:
        return (f"the stability model finds every loop stable (least damping ratio "
                f"{rep.margin:+.3f}, {rep.limiting} loop): the run probably left the linear "
                f"range (contact lost, a singularity, large motions); {generic}")
    g = verdict.gains
    hint = (f"gains that keep it stable: {g!r} (kdgc.{type(g).__name__}.fit)" if g is not None
            else verdict.fit_error)
    return (f"the {rep.limiting} loop is unstable for this arm and contact (spectral radius "
            f"{rep.spectral_radius[rep.limiting]:.4f}, effective mass along E_F "
            f"{rep.effective_mass[0]:.3g} kg against {rep.stiffness:g} N/m); {hint}")
