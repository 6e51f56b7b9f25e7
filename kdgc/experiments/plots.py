"""Figures with the panels of the paper's Figs. 3 and 4."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..simulation import SimulationResult
from .metrics import require_diagnostics

#: the diagnostics the six panels read
PLOT_DIAGNOSTICS = ("f_F", "tangent_err", "phi", "qdot_null", "qdot_null_d")


def plot_run(res: SimulationResult, path=None, title: str | None = None):
    """Six panels: force vs desired, tangential position error, penetration,
    null velocity vs desired, joint torques, joint velocities (time in s).

    Args:
        res: a run with the controller's diagnostics.
        path: write the figure there (PNG) if given. The figure is then built
            without pyplot (a bare ``matplotlib.figure.Figure``): the process's
            backend is left alone (inline plots in notebooks keep working) and
            no pyplot figure is left open.
        title: figure title (default from ``res.meta``).

    Returns:
        The matplotlib figure.

    Raises:
        ConfigurationError: the run has no controller diagnostics (its controller
            was built with ``diagnostics=False``).
    """
    D = require_diagnostics(res, PLOT_DIAGNOSTICS, "plot_run's panels")
    t = res.t
    if path is not None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 9.5))
        axs = fig.subplots(3, 2, sharex=True)
    else:
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(3, 2, figsize=(11, 9.5), sharex=True)
    ax = axs[0, 0]
    f_F = D["f_F"].reshape(len(t), -1)
    fd = D.get("f_F_d")
    for i in range(f_F.shape[1]):
        ax.plot(t, f_F[:, i], label=r"$f_F$" + (f" [{i}]" if f_F.shape[1] > 1 else ""))
    if fd is not None:
        fd = np.asarray(fd).reshape(len(t), -1)
        lab = r"$f_{F,d}$" if "hybrid" in str(res.meta.get("kind", "hybrid")) else \
            r"$K_F K_{env}/(K_F+K_{env})\,\delta_v$ (rest force)"
        for i in range(fd.shape[1]):
            ax.plot(t, fd[:, i], "--", color="k", lw=1, label=lab if i == 0 else None)
    ax.set_ylabel("force on the surface [N]")
    ax.set_title("(a) force along $E_F$")
    ax.legend(loc="lower right", fontsize=8)

    ax = axs[0, 1]
    ax.plot(t, D["tangent_err"] * 1e6)
    ax.set_ylabel(r"$|E_P^T(p_d - p)|$ [µm]")
    ax.set_title("(b) tangential position error")
    ax.set_yscale("symlog", linthresh=1.0)

    ax = axs[1, 0]
    phi = D["phi"].reshape(len(t), -1)
    for i in range(phi.shape[1]):
        ax.plot(t, phi[:, i] * 1e3)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel(r"penetration $\phi(p)$ [mm]")
    ax.set_title("(c) penetration into the surface")

    ax = axs[1, 1]
    qn, qnd = D["qdot_null"], D["qdot_null_d"]
    qn = qn.reshape(len(t), -1)
    qnd = qnd.reshape(len(t), -1)
    for i in range(qn.shape[1]):
        ax.plot(t, qn[:, i], label=r"$\dot q_{null}$" + (f"[{i}]" if qn.shape[1] > 1 else ""))
        ax.plot(t, qnd[:, i], "--", color="k", lw=1,
                label=r"$\dot q_{null,d} = \kappa N^T\nabla m$" if i == 0 else None)
    ax.set_ylabel("null velocity [rad/s]")
    ax.set_title(r"(d) null velocity vs desired (continued basis $N$)")
    ax.legend(loc="best", fontsize=8)

    ax = axs[2, 0]
    for j in range(res.tau.shape[1]):
        ax.plot(t, res.tau[:, j], label=f"τ{j + 1}")
    ax.set_ylabel("joint torque [N m]")
    ax.set_title("(e) joint torques")
    ax.legend(loc="best", fontsize=8, ncol=2)

    ax = axs[2, 1]
    for j in range(res.v.shape[1]):
        ax.plot(t, res.v[:, j], label=rf"$\dot q_{j + 1}$")
    ax.set_ylabel("joint velocity [rad/s]")
    ax.set_title("(f) joint velocities")
    ax.legend(loc="best", fontsize=8, ncol=2)

    for a in axs.flat:
        a.grid(True, alpha=0.3)
    for a in axs[-1]:
        a.set_xlabel("time t [s]")
    for a in axs[:-1].flat:
        a.tick_params(labelbottom=True)
        a.set_xlabel("time t [s]")
    fig.suptitle(title or res.meta.get("experiment", "kdgc run"))
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
