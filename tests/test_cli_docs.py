"""The short things a user reads first: Robot's repr, ``kdgc --help``, ``kdgc view
--no-wait``, the README's impedance example and notebook 03's account of Fig. 4."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

import kdgc
from kdgc import cli

ROOT = Path(__file__).resolve().parents[1]
RST = ("``", ":func:", ":class:", ":meth:", ":attr:", ":data:")


# ---------------------------------------------------------------------- Robot repr
@pytest.mark.parametrize("name", ["panda", "planar3", "xarm7"])
def test_robot_repr_is_short(name):
    robot = kdgc.load_robot(name)
    text = repr(robot)
    assert len(text) < 300 and len(text.splitlines()) <= 2, text
    assert robot.name in text and f"task={robot.task!r}" in text
    for part in (f"nq={robot.nq}", f"nv={robot.nv}", repr(robot.tip_frame),
                 f"m={robot.task_dim}", f"r={robot.redundancy}", robot.urdf_path):
        assert part in text, (part, text)
    assert "Model" not in text and "GeometryModel" not in text
    assert str(robot) == text


def test_robot_repr_without_urdf():
    base = kdgc.load_robot("planar3", load_visuals=False)
    robot = kdgc.Robot(model=base.model, tip_frame="tip", task="xy", name="arm")
    text = repr(robot)
    assert text.startswith("Robot('arm', task='xy', nq=3, nv=3, tip_frame='tip', m=2, r=1")
    assert "urdf_path=None" in text and len(text) < 300
    assert "task='position'" in repr(robot.with_task("position"))


# ---------------------------------------------------------------------- kdgc --help
def _subcommands(parser: argparse.ArgumentParser) -> dict:
    """name -> subparser, as registered on the parser (not from cli.COMMANDS)."""
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return dict(actions[0].choices)


def _help(argv) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--help"])
    assert exc.value.code == 0
    return out.getvalue()


def test_help_lists_every_subcommand_in_plain_text():
    subs = _subcommands(cli.build_parser())
    assert {"paper", "panda", "curved", "view", "robots", "summary"} <= set(subs)
    text = _help([])
    for name in subs:
        # one line per command: "  <name> [args]   <description>"
        lines = [ln for ln in text.splitlines() if re.match(rf"\s+{name}\b", ln)]
        assert len(lines) == 1, (name, text)
        synopsis, description = cli.COMMANDS[name]
        assert synopsis in lines[0] and description in lines[0]
    for bad in RST:
        assert bad not in text, (bad, text)
    assert text.startswith("usage: kdgc [-h] COMMAND ...")
    assert "kdgc COMMAND --help" in text


@pytest.mark.parametrize("name", ["paper", "panda", "curved", "view", "robots", "summary"])
def test_subcommand_help_is_plain_text(name):
    text = _help([name])
    assert text.startswith(f"usage: kdgc {name} ")
    if name == "view":
        assert "started and stopped again" in text and "(no server)" in text
    else:
        assert cli.COMMANDS[name][1][1:] in text  # its one-line description
    for bad in RST:
        assert bad not in text, (bad, text)


def test_every_registered_subcommand_has_a_table_row():
    assert set(_subcommands(cli.build_parser())) == set(cli.COMMANDS)


# ---------------------------------------------------------------------- kdgc view --no-wait
def test_view_no_wait_says_the_viewer_is_gone(capsys):
    assert cli.main(["view", "planar3", "--no-wait"]) == 0
    out = capsys.readouterr().out
    assert "stopped it again" in out and "nothing serves that URL now" in out
    assert "--html PATH" in out
    assert "You can open the visualizer" not in out  # meshcat's banner would say the opposite
    assert len(re.findall(r"http://127\.0\.0\.1:\d+", out)) == 1


def test_view_html_no_wait_writes_the_page_only(tmp_path, capsys):
    path = tmp_path / "p3.html"
    assert cli.main(["view", "planar3", "--html", str(path), "--no-wait"]) == 0
    out = capsys.readouterr().out
    assert path.stat().st_size > 100_000 and "no server needed" in out
    assert "http://" not in out


def test_view_open_with_no_wait_is_refused(capsys):
    assert cli.main(["view", "planar3", "--no-wait", "--open"]) == 2
    err = capsys.readouterr().err
    assert "--open" in err and "--no-wait" in err and "--html PATH" in err


# ---------------------------------------------------------------------- README
def _usage_impedance_block() -> tuple[str, str]:
    """The README's impedance example (a subsection of "## Usage") and the output it shows."""
    readme = (ROOT / "README.md").read_text()
    usage = readme[readme.index("\n## Usage\n"):]
    usage = usage[:usage.index("\n## ", 1)]
    assert "\n### Impedance control\n" in usage
    section = usage[usage.index("\n### Impedance control\n"):]
    code, shown = re.findall(r"```python\n(.*?)```\s*```\n(.*?)```", section, flags=re.S)[0]
    return code, shown


def test_readme_impedance_example_runs_and_prints_what_it_shows():
    code, shown = _usage_impedance_block()
    assert "ImpedanceController" in code and "paper_wall" not in code
    from kdgc.experiments.paper import paper_setup

    robot, ctrl, _ = paper_setup("impedance")  # compile the step first (cached on disk)
    ctrl(0.0, robot.q0, np.zeros(robot.nv), np.zeros(2))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # (its speed is the benchmarks', not a test's)
        exec(compile(code, "README.md", "exec"), {})
    assert out.getvalue() == shown
    measured, predicted = (float(x) for x in re.findall(r"(\d+\.\d+) N", shown))
    assert predicted == pytest.approx(1000 * 1e5 / (1000 + 1e5) * 0.01, abs=5e-4)
    assert abs(measured - predicted) < 0.01


# ---------------------------------------------------------------------- notebook 03
def test_notebook_03_says_the_force_leads_the_rest_force():
    nbformat = pytest.importorskip("nbformat")
    from kdgc.experiments import paper_wall
    from kdgc.experiments.paper import K_ENV

    nb = nbformat.read(ROOT / "notebooks" / "03_paper_impedance.ipynb", as_version=4)
    text = next(c.source for c in nb.cells
                if c.cell_type == "markdown" and c.source.startswith("## Fig. 4"))
    assert "leads" in text and "lags it" not in text
    res = paper_wall("impedance")
    t, f, rest = res.t, res.f[:, 0], res.diagnostics["f_F_d"][:, 0]
    i = int(np.argmin(np.abs(t - 0.4)))
    # the numbers the text quotes at t = 0.4 s, and the damper term it explains them with
    assert f"{f[i]:.2f} N" in text and f"{rest[i]:.2f} N" in text
    assert f"{f[i] - rest[i]:.2f} N" in text
    damper = K_ENV / (1000.0 + K_ENV) * 100.0 * 0.05 / 0.8
    assert f"{damper:.2f}" in text and abs(f[i] - rest[i] - damper) < 0.3
    j = int(np.argmin(np.abs(t - 1.0)))
    assert f"{-(f[j] - rest[j]):.1f} N *below*" in text


def test_simulation_result_repr_is_short():
    robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid")
    res = kdgc.simulate(robot, ctrl, contact, duration=0.05)
    text = repr(res)
    assert len(text) < 200 and "planar3" in text and "51 samples" in text


# ---------------------------------------------------------------------- progress bars
class _Stop(Exception):
    pass


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("command, runner", [("paper", "paper_wall"),
                                             ("panda", "validation.panda_table")])
@pytest.mark.parametrize("tty, flag, expected", [(False, [], False), (True, [], True),
                                                 (True, ["--no-progress"], False)])
def test_progress_bars_only_on_a_terminal(command, runner, tty, flag, expected, tmp_path,
                                          monkeypatch):
    """Off a terminal (make demo into a log or a pipe) a bar's redraws would end up inside
    the metrics tables: the commands draw bars only when stderr is a terminal."""
    import kdgc.experiments
    import kdgc.experiments.validation

    seen = []

    def fake(*args, progress, **kwargs):
        seen.append(progress)
        raise _Stop

    module = kdgc.experiments.validation if "." in runner else kdgc.experiments
    monkeypatch.setattr(module, runner.split(".")[-1], fake)
    if tty:
        monkeypatch.setattr("sys.stderr", _Terminal())
    with pytest.raises(_Stop):
        cli.main([command, "--out", str(tmp_path), *flag])
    assert seen == [expected]


# ---------------------------------------------------------------------- README robustness
@pytest.mark.slow
def test_readme_robustness_example_prints_the_numbers_the_text_gives():
    """The force error the Robustness section quotes is what its own snippet prints."""
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("\n## Robustness\n"):]
    section = section[:section.index("\n## ", 1)]
    code, shown = re.findall(r"```python\n(.*?)```\s*```\n(.*?)```", section, flags=re.S)[0]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    assert out.getvalue() == shown
    fmax, frms = re.findall(r"(\d+\.\d+) N", shown)
    assert f"true force error of {fmax} N max and {frms} N rms over 0.1-1 s" in \
        " ".join(section.split())
