"""kdgc.hardware.Franka's arguments and an address with no robot: refused before a
connection, or when it fails, with no server to start (so outside the robot mark, in the
parallel run; tests/test_franka.py has the tests against franky-sim)."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.hardware import Franka, HardwareError

pytest.importorskip("pylibfranka")


@pytest.mark.parametrize("kw, match", [
    (dict(address=""), "address must be"),
    (dict(force="sensor"), "force must be 'robot'"),
    (dict(realtime="yes"), "realtime must be 'ignore' or 'enforce'"),
    (dict(watchdog="yes"), "watchdog must be True or False"),
    (dict(cpu_latency=-1), "cpu_latency must be None or a whole number"),
    (dict(cpu_latency=True), "cpu_latency must be None or a whole number"),
    (dict(wait="busy"), "wait must be 'spin'"),
    (dict(gravity=np.zeros(7)), "gravity must be the model of the gravity the robot adds"),
    (dict(gravity="planar3"), "nq = 3"),
])
def test_bad_franka_arguments_are_refused(kw, match):
    args = {"address": "127.0.0.1", **kw}
    if isinstance(args.get("gravity"), str):  # (a kdgc.Robot of another arm)
        args["gravity"] = kdgc.load_robot("planar3")
    with pytest.raises(kdgc.ConfigurationError, match=match):
        Franka(args.pop("address"), **args)


def test_unreachable_robot_is_a_hardware_error():
    with pytest.raises(HardwareError, match="cannot use the Franka"):
        Franka("127.0.0.9")
