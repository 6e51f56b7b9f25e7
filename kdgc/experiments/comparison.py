"""The KDGC hybrid law against the classical operational-space hybrid law.

The same tasks, gains and null objective for both laws (:class:`~kdgc.HybridController`
and :class:`~kdgc.OSCHybridController` with the numbers of :class:`~kdgc.HybridGains`), on
four surfaces, with and without friction:

* ``"wall"``: the paper's planar 3-DOF arm along the wall x = 0.4 m, 10 → 50 N (the
  paper's force step at t = 0);
* ``"table"``: the Panda ("position") sliding 0.2 m along +y on a table, 0 → 30 N;
* ``"arc"``: the planar arm along an arc of a disc of radius 0.3 m, 0 → 50 N;
* ``"ball"``: the Panda over a ball of radius 0.3 m along a great circle, 0 → 30 N.

The geometry is that of :mod:`kdgc.experiments.paper` and
:mod:`kdgc.experiments.validation`. What tells the laws apart: the KDGC law feeds the
measured tangential force through (it rejects friction), keeps the Ė terms of a curved
surface and controls the null motion q̇_null,d = Nᵀg exactly; the classical law selects the
directions at the tip with Ω = E_PE_Pᵀ, Ω̃ = E_FE_Fᵀ and does none of the three.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from kdgc.control.controllers import HybridController, OSCHybridController
from kdgc.control.gains import HybridGains, OSCGains, gain_units
from kdgc.control.null_objectives import Manipulability
from kdgc.control.references import LSPB, Arc, Quintic
from kdgc.errors import ConfigurationError
from kdgc.ik import solve_position
from kdgc.registry import load_robot
from kdgc.simulation.contact import SpringDamperContact
from kdgc.simulation.loop import simulate
from kdgc.simulation.samples import max_or_nan, rms_or_nan, window_mask
from kdgc.surfaces import Plane, Sphere

#: the runs, the laws and the frictions compared by default
SCENARIOS = ("wall", "table", "arc", "ball")
LAWS = ("kdgc", "osc")
FRICTIONS = (0.0, 0.3)
#: the wall's and the other surfaces' contact: K [N/m], D [N s/m]
STIFFNESS, DAMPING = 1e5, 100.0
#: the tracking metrics skip the force step's ringing at the start [s]
SETTLE = 0.1
DURATION = 1.5


def _controller(law: str, robot, surface, position, force, kappa: float):
    gains = HybridGains()
    null = Manipulability(kappa)
    if law == "kdgc":
        return HybridController(robot, surface, gains, position=position, force=force,
                                null=null)
    shared = {k: v for k, v in asdict(gains).items() if k in gain_units(OSCGains)}
    return OSCHybridController(robot, surface, OSCGains(**shared), position=position,
                               force=force, null=null)


def setup(scenario: str, law: str, friction: float = 0.0):
    """(robot, controller, contact, q0) of one run.

    Args:
        scenario: one of :data:`SCENARIOS`.
        law: "kdgc" (:class:`~kdgc.HybridController`) or "osc"
            (:class:`~kdgc.OSCHybridController`).
        friction: Coulomb coefficient μ of the surface [-].
    """
    if scenario not in SCENARIOS:
        raise ConfigurationError(f"unknown scenario {scenario!r}; choose one of "
                                 f"{', '.join(SCENARIOS)}")
    if law not in LAWS:
        raise ConfigurationError(f"unknown law {law!r}; choose 'kdgc' (the KDGC hybrid law) "
                                 "or 'osc' (the operational-space hybrid law)")
    if scenario in ("wall", "arc"):
        robot = load_robot("planar3")
        force = LSPB([10.0 if scenario == "wall" else 0.0], [50.0], 1.0, 0.2)
        kappa = 100.0
        if scenario == "wall":
            surface = Plane(point=[0.4, 0.0], normal=[1.0, 0.0])
            position = Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0)
            q0 = robot.q0
        else:
            c, R = np.array([0.7, 0.0]), 0.3
            surface = Sphere(center=c, radius=R)
            position = Arc(center=c, radius=R, start_angle=np.pi + 0.5,
                           goal_angle=np.pi - 0.5, duration=1.0)
            q0 = solve_position(robot, position(0.0)[0], robot.q0)
    else:
        robot = load_robot("panda", task="position")
        force = LSPB([0.0], [30.0], 1.0, 0.2)
        kappa = 10.0
        q0 = robot.q0
        p0 = robot.compute(q0, np.zeros(robot.nv)).p
        if scenario == "table":
            surface = Plane(point=p0, normal=[0.0, 0.0, -1.0])
            position = Quintic(p0, p0 + [0.0, 0.2, 0.0], 1.0)
        else:
            c, R = p0 - [0.0, 0.0, 0.3], 0.3
            surface = Sphere(center=c, radius=R)
            position = Arc(center=c, radius=R, start_angle=np.pi / 2,
                           goal_angle=np.pi / 2 - 0.6, duration=1.0, u=[0.0, 1.0, 0.0],
                           w=[0.0, 0.0, 1.0])
    ctrl = _controller(law, robot, surface, position, force, kappa)
    contact = SpringDamperContact(surface, STIFFNESS, DAMPING, friction=friction)
    return robot, ctrl, contact, q0


def metrics(res) -> dict:
    """The compared numbers of a run (after the first :data:`SETTLE` s): the largest
    tangential error ‖E_PE_Pᵀe‖ [m], the RMS and the end force error along E_F [N], the
    null-velocity error ‖P_null(g − q̇)‖ at the end [rad/s]."""
    d, t = res.diagnostics, res.t
    w = window_mask(t, SETTLE)
    fe = np.linalg.norm(d["f_F"] - d["f_F_d"], axis=1)
    return {"tangent_err_max": max_or_nan(d["tangent_err"][w]),
            "force_err_rms": rms_or_nan(fe[w]),
            "force_err_end": float(fe[-1]) if fe.size else float("nan"),
            "null_err_end": float(d["null_err"][-1]) if len(t) else float("nan"),
            "complete": bool(res.meta.get("complete", True))}


def run(scenario: str, law: str, friction: float = 0.0, engine="kdgc",
        result: bool = False):
    """Simulate one run for :data:`DURATION` s; its :func:`metrics` (with the
    :class:`~kdgc.SimulationResult` as well when ``result``)."""
    robot, ctrl, contact, q0 = setup(scenario, law, friction)
    res = simulate(robot, ctrl, contact, q0=q0, duration=DURATION, engine=engine)
    row = {"scenario": scenario, "law": law, "friction": friction, **metrics(res)}
    return (row, res) if result else row


def compare(scenarios=SCENARIOS, frictions=FRICTIONS, engine="kdgc"):
    """Every scenario × friction × law: (a pandas DataFrame of the metrics, with the ratio
    osc / kdgc of each error, and {(scenario, friction, law): result})."""
    import pandas as pd

    rows, results = [], {}
    for scenario in scenarios:
        for mu in frictions:
            for law in LAWS:
                row, res = run(scenario, law, mu, engine=engine, result=True)
                rows.append(row)
                results[scenario, mu, law] = res
    df = pd.DataFrame(rows)
    wide = df.pivot_table(index=["scenario", "friction"], columns="law",
                          values=["tangent_err_max", "force_err_rms"], sort=False)
    for metric in ("tangent_err_max", "force_err_rms"):
        ratio = wide[metric]["osc"] / wide[metric]["kdgc"]
        df[f"{metric}_ratio"] = [ratio[s, mu] for s, mu in zip(df["scenario"], df["friction"],
                                                                  strict=True)]
    return df, results


def plot(results: dict, path=None):
    """Tangential and force errors against time, one column per scenario, both laws (KDGC
    solid, operational-space dashed), one colour per friction; written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(s for s, _, _ in results))
    mus = sorted({mu for _, mu, _ in results})
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 6.4),
                             squeeze=False, sharex=True)
    colours = ("#1f6fb4", "#d1495b", "#4c9f70", "#9467bd")
    for c, scenario in enumerate(scenarios):
        for i, mu in enumerate(mus):
            for law, style in (("kdgc", "-"), ("osc", "--")):
                res = results.get((scenario, mu, law))
                if res is None:
                    continue
                d = res.diagnostics
                label = f"{'KDGC' if law == 'kdgc' else 'OSC'}, μ = {mu:g}"
                axes[0, c].semilogy(res.t, np.maximum(d["tangent_err"], 1e-9), style,
                                    color=colours[i % 4], lw=1.2, label=label)
                fe = np.linalg.norm(d["f_F"] - d["f_F_d"], axis=1)
                axes[1, c].semilogy(res.t, np.maximum(fe, 1e-6), style, color=colours[i % 4],
                                    lw=1.2, label=label)
        axes[0, c].set_title(scenario)
        axes[1, c].set_xlabel("t [s]")
    axes[0, 0].set_ylabel("tangential error ‖E_PE_Pᵀe‖ [m]")
    axes[1, 0].set_ylabel("force error along E_F [N]")
    axes[0, -1].legend(fontsize=8, loc="best")
    fig.suptitle("KDGC hybrid law (solid) against the operational-space hybrid law (dashed)")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def markdown(df) -> str:
    """The comparison table in markdown (errors and the ratio osc / kdgc)."""
    lines = ["| run | μ | law | tangential error [m] | force error RMS [N] | "
             "ratio osc/kdgc (tangential, force) |", "|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        ratio = (f"{r['tangent_err_max_ratio']:.2f}, {r['force_err_rms_ratio']:.2f}"
                 if r["law"] == "osc" else "")
        lines.append(f"| {r['scenario']} | {r['friction']:g} | {r['law']} | "
                     f"{r['tangent_err_max']:.3g} | {r['force_err_rms']:.3g} | {ratio} |")
    return "\n".join(lines)
