"""A Franka (FR3) through pylibfranka, Franka Robotics' own Python client of libfranka
(``pip install kdgc[franka]``), as a :class:`kdgc.hardware.RobotInterface`.

Conventions (docs/hardware.md):

* **gravity**: the robot adds g(q) to every torque it is sent, so the loop writes kdgc's
  τ − g(q) (``adds_gravity = True``), g(q) of the robot's own gravity model where one is
  given (``gravity=``), else kdgc's; ``res.diagnostics["tau_written"]`` is that, as sent;
* **limits**: 1000 N m/s torque rate and 87 N m (joints 1–4) / 12 N m (joints 5–7)
  effort, Franka's, applied by the safety layer before anything is sent;
* **force** ``"robot"``: the robot's own estimate ``O_F_ext_hat_K`` is the wrench the
  **environment applies on the robot**, in the base frame, at the stiffness frame K (the
  TCP by default); kdgc's f is the force the **robot applies**: the state's wrench is
  −O_F_ext_hat_K; ``"observer"``: kdgc's own estimate from the measured joint torques
  ``tau_J`` and the model (:mod:`kdgc.hardware._observer`), at kdgc's tip;
* **collision thresholds**: set to :data:`CONTACT_THRESHOLDS` (100 N m, 100 N: the
  values of Franka's own force-control examples), so that a deliberate contact does not
  trip the robot's reflex; the safety layer's ``max_force`` bounds the force instead.
"""

from __future__ import annotations

import select
import struct
import time
import warnings
import weakref

import numpy as np
import pinocchio as pin

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError, KdgcWarning, ModelMismatch
from kdgc.hardware import _watchdog
from kdgc.hardware._observer import MomentumObserver
from kdgc.robot import mass_matrix
from kdgc.simulation.interface import RobotState, gravity_model_of
from kdgc.simulation.safety import HardwareError

#: Franka's torque rate limit [N m/s] per joint
RATE_LIMIT = 1000.0
#: Franka's effort limits [N m] (joints 1–4, 5–7)
EFFORT_LIMIT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: collision thresholds for contact work: (lower, upper) torque [N m], (lower, upper) force
#: [N] (Franka's force-control examples)
CONTACT_THRESHOLDS = ((100.0,) * 7, (100.0,) * 7, (100.0,) * 6, (100.0,) * 6)
_clock, _array, _negative, _FLOAT = time.perf_counter, np.array, np.negative, np.float64
#: default tolerance of the start-up model check: ‖M_kdgc − M_robot‖ / ‖M_robot‖ [-]
MODEL_RTOL = 0.01
#: absolute tolerance of the gravity and Coriolis checks [N m]
MODEL_ATOL = 0.5
#: where the robot's model gives no gravity (a simulator's), the measured tau_J stands for
#: it once the arm is at rest: every joint's speed at most REST_SPEED [rad/s] over
#: REST_WINDOW [s] of successive states, waited for up to REST_WAIT [s] (the robot's clock);
#: an arm still moving then has its gravity not checked, with a KdgcWarning (docs/hardware.md)
REST_SPEED, REST_WINDOW, REST_WAIT = 1e-3, 0.05, 1.0
#: with ``wait="spin"``, the longest the loop polls libfranka's UDP socket for the next
#: state [s] before it leaves the wait to libfranka's blocking receive (two periods: a
#: state that late is a missed cycle either way)
SPIN_LIMIT = 2e-3


def _pylibfranka():
    try:
        import pylibfranka
    except ImportError as exc:
        raise ConfigurationError(
            "kdgc.hardware.Franka needs pylibfranka: pip install 'kdgc[franka]'") from exc
    return pylibfranka


def _hold_cpu_latency(us):
    """The open ``/dev/cpu_dma_latency`` holding a PM QoS request of ``us`` [µs] (Linux
    keeps it while the file is open), or None where it cannot be made or ``us`` is None."""
    if us is None:
        return None
    try:
        fh = open("/dev/cpu_dma_latency", "wb", buffering=0)  # noqa: SIM115 (held open)
    except OSError:
        return None
    try:
        fh.write(struct.pack("i", int(us)))
    except OSError:
        fh.close()
        return None
    return fh


def _robot_errors(plf) -> tuple:
    return (plf.ControlException, plf.NetworkException, plf.RealtimeException,
            plf.CommandException, plf.FrankaException, plf.InvalidOperationException)


class Franka:
    """A Franka arm at ``address`` (real, or a simulator speaking its protocol).

    Connects, sets the collision thresholds and checks the model at construction; the
    torque control starts at the first :meth:`read_state` (kdgc.hardware.run).

    Args:
        address: the robot's host name or IP address.
        robot: the kdgc model of the arm (None: ``kdgc.load_robot("fr3")``).
        force: the wrench handed to the controller: "robot" (−O_F_ext_hat_K, the robot's
            estimate, base frame), "observer" (kdgc's momentum observer on the measured
            joint torques tau_J, link-side as an FR3 measures them, and the model, at the
            model's tip, world; it reads what the joints transmit, so it stays the
            physical force where the arm cannot move), a callable (t [s], q, v) -> (6,)
            wrench the robot applies [N, N m], world (a user's force-torque sensor turned
            into that convention), or None (no force: zero).
        realtime: "ignore" (pylibfranka's RealtimeConfig.kIgnore: any kernel) or "enforce"
            (a real-time kernel required; use it on a real robot).
        check_model: compare kdgc's M(q), Coriolis and gravity with the robot's
            ``load_model()`` at the measured start state and refuse a difference
            (``model_check`` holds the numbers). M(q) is compared without the model's
            armature: libfranka's model is the links' own, without the motor inertia,
            which a model may declare with ``Robot.with_joints(armature=)``. Where that
            model gives no gravity (a simulator's) the measured tau_J stands for it once
            the arm is at rest, waited for up to :data:`REST_WAIT`; an arm still moving
            then has its gravity not checked, with a KdgcWarning (docs/hardware.md).
        rtol: the mass matrix's tolerance (relative, Frobenius norm) [-].
        thresholds: the collision thresholds (lower τ (7,), upper τ (7,) [N m], lower f
            (6,), upper f (6,) [N]), or None to leave the robot's own.
        cpu_latency: the wake-up latency [µs] of the CPUs requested from Linux while
            connected (PM QoS, ``/dev/cpu_dma_latency``, held open until :meth:`close`):
            0 keeps the cores out of their deep idle states, whose wake-up adds to every
            cycle after the wait for the state (on franky-sim here the FR3 table task
            tracked 8.6e-5 m with it, 1.1-6.9e-4 m with a ringing force loop without it,
            on an idle machine); None leaves the system's setting. Where the request cannot
            be made (not Linux, no permission) it is skipped: ``describe()["cpu_latency"]``
            says what was requested, or None.
        watchdog: watch the robot's connection from another process
            (:mod:`kdgc.hardware._watchdog`): a connection the robot closes mid-run is a
            HardwareError within milliseconds instead of libfranka's 1 s receive timeout
            (Linux; ``describe()["watchdog"]`` says whether it runs).
        wait: how the loop waits for the robot's next state: "spin" polls libfranka's UDP
            socket (``poll()`` with no timeout, at most :data:`SPIN_LIMIT`) until the state
            is there, then reads it; the core stays busy between cycles, so the cycle does
            not start on a core woken from idle, with its caches cold (here that wake-up
            made every cycle 2-3x slower: the loop's own p99 143 us blocking, see
            docs/hardware.md, "Waiting for the state"); it uses one core fully while the
            torque control runs. "block" leaves the wait to libfranka's blocking receive
            (the core idles).
            Where libfranka's socket is not found (not Linux), it is "block":
            ``describe()["wait"]`` says which.
        gravity: the model of the gravity torque the robot adds to every command (a
            :class:`kdgc.Robot` or a ``pinocchio.Model`` of the same 7 joints), which the
            loop takes off kdgc's τ; None: kdgc's ``robot``. A Franka adds its own model's
            gravity, with the load set on it: where kdgc's model differs from that (within
            the model check's 0.5 N m), the difference stays on the arm as a steady torque
            that the force loop's integral works off only over seconds. On franky-sim
            (``kdgc.hardware.franky_sim.gravity_model()``) the FR3 table task's end force
            error is 0.1 mN with it, 0.6 mN with kdgc's (docs/hardware.md). Where the
            robot's model gives gravity, the start-up check compares this model's with it
            too (``model_check["added_gravity_abs"]``).

    Raises:
        ConfigurationError: a bad argument, or pylibfranka missing.
        ModelMismatch: kdgc's model differs from the robot's (the numbers are given).
        HardwareError: the robot cannot be reached.
    """

    dt = 1e-3
    adds_gravity = True

    def __init__(self, address: str, robot=None, force="robot", realtime: str = "ignore",
                 check_model: bool = True, rtol: float = MODEL_RTOL,
                 thresholds=CONTACT_THRESHOLDS, watchdog: bool = True,
                 cpu_latency: int | None = 0, wait: str = "spin", gravity=None):
        from kdgc.registry import load_robot
        from kdgc.robot import require_robot

        if not isinstance(address, str) or not address:
            raise ConfigurationError(f"address must be the robot's host name or IP address "
                                     f"(a str), got {address!r}")
        if not (force is None or (isinstance(force, str) and force in ("robot", "observer"))
                or callable(force)):
            raise ConfigurationError(
                f"force must be 'robot' (the robot's estimate O_F_ext_hat_K), 'observer' "
                f"(kdgc's, from the measured joint torques and the model), a callable "
                f"(t, q, v) -> wrench (6,) [N, N m] the robot applies, world, or None; got "
                f"{force!r}")
        if realtime not in ("ignore", "enforce"):
            raise ConfigurationError(f"realtime must be 'ignore' or 'enforce' (a real-time "
                                     f"kernel, on a real robot), got {realtime!r}")
        if not isinstance(watchdog, bool | np.bool_):
            raise ConfigurationError(f"watchdog must be True or False, got {watchdog!r}")
        if cpu_latency is not None and (isinstance(cpu_latency, bool | np.bool_)
                                        or not isinstance(cpu_latency, int | np.integer)
                                        or cpu_latency < 0):
            raise ConfigurationError(f"cpu_latency must be None or a whole number of "
                                     f"microseconds >= 0 (0: no deep idle states while "
                                     f"connected), got {cpu_latency!r}")
        if wait not in ("spin", "block"):
            raise ConfigurationError(f"wait must be 'spin' (poll for the next state: the "
                                     f"core stays busy and warm) or 'block' (libfranka's "
                                     f"blocking receive), got {wait!r}")
        self.robot = load_robot("fr3") if robot is None else require_robot(robot)
        if self.robot.nv != 7:
            raise ConfigurationError(f"a Franka has 7 joints, the robot model "
                                     f"'{self.robot.name}' has {self.robot.nv}")
        self.address, self.force, self.realtime = address, force, realtime
        self.gravity_model = gravity_model_of(
            gravity, self.robot.nq, self.robot.nv, "gravity",
            " (franky-sim's: kdgc.hardware.franky_sim.gravity_model()), or None for kdgc's "
            "own")
        self.rtol = as_scalar(rtol, "rtol")
        self.effort_limit = np.array(EFFORT_LIMIT)
        self.rate_limit = np.full(7, RATE_LIMIT)
        self._plf = plf = _pylibfranka()
        self._errors = _robot_errors(plf)
        self._data = self.robot.model.createData()
        self._observer = MomentumObserver(self.robot) if force == "observer" else None
        self._ctrl = None
        self._pending = False
        self._last = np.zeros(7)
        self._cmd = plf.Torques([0.0] * 7)
        self._t = 0.0
        # perf_counter() when each readOnce was called and returned [s]: the wait for the
        # robot's state is between them, the loop's own time between a return and the next
        # call (benchmarks/bench_hardware.py)
        self.read_calls: list[float] = []
        self.read_returns: list[float] = []
        # the time each writeOnce took [s] (libfranka's send: not the loop's own time)
        self.write_times: list[float] = []
        self._latency = _hold_cpu_latency(cpu_latency)
        self.cpu_latency = None if self._latency is None else int(cpu_latency)
        self._watchdog = None
        config = (plf.RealtimeConfig.kIgnore if realtime == "ignore"
                  else plf.RealtimeConfig.kEnforce)
        find = watchdog or wait == "spin"
        before = _watchdog.socket_fds() if find else None
        try:
            self._franka = plf.Robot(address, config)
            sockets = _watchdog.libfranka_sockets(before) if find else None
            if thresholds is not None:
                self._franka.set_collision_behavior(*[list(x) for x in thresholds])
            self.model_check = self._check_model() if check_model else None
        except self._errors as exc:
            if self._latency is not None:  # (released: no connection to hold it for)
                self._latency.close()
                self._latency = None
            raise HardwareError(f"cannot use the Franka at {address!r}: "
                                f"{type(exc).__name__}: {exc}") from exc
        # the poll of libfranka's UDP socket for wait="spin" (its bound method), or None
        self._spin = None
        if sockets is not None and wait == "spin":
            poller = select.poll()
            poller.register(sockets[1], select.POLLIN)  # (POLLERR, POLLHUP: always)
            self._spin = poller.poll
        self.wait = "spin" if self._spin is not None else "block"
        #: the waits of ``wait="spin"`` that reached :data:`SPIN_LIMIT` without a state
        self.spin_timeouts = 0
        if sockets is not None and watchdog:
            try:
                self._watchdog = _watchdog.ConnectionWatchdog(*sockets)
            except OSError:  # no interpreter to start (an embedded Python): libfranka's 1 s
                self._watchdog = None
            else:  # (ended with the object: its copies of the sockets keep the connection)
                self._stop_watchdog = weakref.finalize(self, self._watchdog.stop)

    # ------------------------------------------------------------ start-up
    def _check_model(self) -> dict:
        """Compare kdgc's dynamics with the robot's ``load_model()`` at the measured state.

        M(q) and the Coriolis torque are compared at the first state, moving or not. The
        gravity torque is the model's where it gives one (a real robot's); where it gives
        none (franky-sim's: no gravity vector in its state) the measured tau_J stands for
        it, but only at rest (moving, tau_J also holds M q̈ + C v and what the model does
        not know: a simulator's joint friction and motor armature). The check then waits
        up to :data:`REST_WAIT` for the arm to come to rest (a previous client's run may
        have left it moving) and, if it does not, leaves the gravity unchecked and says
        so (``gravity_from``, a KdgcWarning)."""
        state = self._franka.read_once()
        model = self._franka.load_model()
        q, v = np.array(state.q), np.array(state.dq)
        M_r = np.array(model.mass(state)).reshape(7, 7, order="F")
        c_r, g_r = np.array(model.coriolis(state)), np.array(model.gravity(state))
        rm, data = self.robot.model, self._data
        # (libfranka's model is the links' own: the motor inertia a kdgc model declares as
        # armature, Robot.with_joints, is not in it)
        M = mass_matrix(rm, data, q) - np.diag(np.asarray(rm.armature, dtype=float))
        c = pin.computeCoriolisMatrix(rm, data, q, v) @ v
        eM = float(np.linalg.norm(M - M_r) / np.linalg.norm(M_r))
        ec = float(np.abs(c - c_r).max())
        rest_after, g = None, None
        if np.all(g_r == 0.0):  # the robot's model gives no gravity (a simulator's)
            rest = self._rest(state)
            if rest[0] is None:
                speed, joint = rest[1:]
                g_source = (f"not checked: the arm moved (joint {joint} at up to {speed:.2g} "
                            f"rad/s) and did not come to rest within {REST_WAIT:g} s")
                warnings.warn(
                    f"the Franka at {self.address!r}: kdgc's gravity torque was not checked: "
                    f"the robot's model gives none (a simulator's) and the measured tau_J "
                    f"stands for it only at rest (every joint at most {REST_SPEED:g} rad/s "
                    f"for {REST_WINDOW:g} s), but the arm moved (joint {joint} at up to "
                    f"{speed:.2g} rad/s) and did not come to rest within {REST_WAIT:g} s. The "
                    f"mass matrix and the Coriolis torque were checked; connect with the arm "
                    f"still to check the gravity too", KdgcWarning, stacklevel=3)
            else:
                q_rest, g_r, rest_after = rest
                g_source = "tau_J at rest"
                g = pin.computeGeneralizedGravity(rm, data, q_rest).copy()
        else:
            g_source = "load_model().gravity"
            g = pin.computeGeneralizedGravity(rm, data, q).copy()
        eg = None if g is None else float(np.abs(g - g_r).max())
        # the gravity model given for what the robot adds, against the robot's model's
        added = self.gravity_model
        ea = None
        if added is not None and g_source == "load_model().gravity":
            ea = float(np.abs(pin.computeGeneralizedGravity(added, added.createData(), q)
                              - g_r).max())
            if ea > MODEL_ATOL:
                raise ModelMismatch(
                    f"the gravity model given to Franka(gravity=) is not the robot's at "
                    f"{self.address}: at the measured q its gravity torque differs from the "
                    f"robot's load_model() by {ea:.3g} N m (tolerance {MODEL_ATOL:g} N m); give "
                    f"the model the robot adds gravity with (its load too), or None")
        check = {"mass_rel": eM, "coriolis_abs": ec, "gravity_abs": eg,
                 "added_gravity_abs": ea,
                 "gravity_from": g_source, "speed": float(np.abs(v).max()),
                 "rest_after": rest_after, "rtol": self.rtol, "atol": MODEL_ATOL}
        if eM > self.rtol or ec > MODEL_ATOL or (eg is not None and eg > MODEL_ATOL):
            if eg is None:
                gravity = f"the gravity torque was {g_source}"
            else:
                j = int(np.argmax(np.abs(g - g_r)))
                gravity = (f"the gravity torque by {eg:.3g} N m (tolerance {MODEL_ATOL:g} N m; "
                           f"joint {j + 1}: kdgc {g[j]:.4g}, robot {g_r[j]:.4g} N m, from "
                           f"{g_source})")
            raise ModelMismatch(
                f"kdgc's model '{self.robot.name}' is not the robot's at {self.address}: at the "
                f"measured q the mass matrix differs by {eM:.3g} (relative, Frobenius; "
                f"tolerance {self.rtol:g}), the Coriolis torque by {ec:.3g} N m (tolerance "
                f"{MODEL_ATOL:g} N m) and {gravity}; M(q) diagonal "
                f"kdgc {np.round(np.diag(M), 4).tolist()}, robot "
                f"{np.round(np.diag(M_r), 4).tolist()} kg m²; load the robot's own model "
                f"(kdgc.load_robot('fr3') for an FR3, with its load)")
        return check

    def _rest(self, state):
        """The arm at rest from ``state`` on: (q [rad], tau_J [N m], the means over the first
        :data:`REST_WINDOW` of successive states with every joint's speed at most
        :data:`REST_SPEED`; the robot's time until then [s]), or, if it did not come to rest
        within :data:`REST_WAIT`, (None, the highest speed seen [rad/s], its joint, from 1)."""
        t0 = state.time.to_sec()
        window, fastest = [], (0.0, 0)
        while True:
            t, v = state.time.to_sec(), np.abs(state.dq)
            if v.max() > REST_SPEED:
                window = []
                fastest = max(fastest, (float(v.max()), int(np.argmax(v))))
            else:
                window.append((t, state.q, state.tau_J))
                if t - window[0][0] >= REST_WINDOW - 1e-9:
                    return (np.mean([w[1] for w in window], axis=0),
                            np.mean([w[2] for w in window], axis=0), window[0][0] - t0)
            if t - t0 >= REST_WAIT:
                return None, fastest[0], fastest[1] + 1
            state = self._franka.read_once()

    # ------------------------------------------------------------ the interface
    def read_state(self) -> RobotState:
        """The robot's next state (blocks in readOnce until it comes, 1 ms)."""
        ctrl = self._ctrl
        try:
            if ctrl is None:
                ctrl = self._ctrl = self._franka.start_torque_control()
                self._t = 0.0
                if self._observer is not None:
                    self._observer.reset()
            w0 = _clock()
            spin = self._spin
            if spin is not None:  # the state is there (or SPIN_LIMIT): readOnce then takes
                end = w0 + SPIN_LIMIT  # it from the socket without blocking
                while not spin(0):
                    if _clock() >= end:  # (counted: a 1 kHz robot is never that late)
                        self.spin_timeouts += 1
                        break
            s, d = ctrl.readOnce()
            w1 = _clock()
        except self._errors as exc:
            self._ctrl, self._pending = None, False
            raise self._failure(exc) from exc
        self.read_calls.append(w0)
        self.read_returns.append(w1)
        self._pending = True
        step = d.to_sec()
        self._t = t = self._t + step
        force = self.force
        # tau_J_d: the command the robot applied over the last period, without gravity
        # (libfranka: "desired link-side joint torque without gravity")
        if force == "robot":  # one array of q, dq, tau_J, tau_J_d, the wrench (views of it)
            x = _array(s.q + s.dq + s.tau_J + s.tau_J_d + s.O_F_ext_hat_K, _FLOAT)
            wrench = x[28:]
            _negative(wrench, out=wrench)  # the environment on the robot → the robot's
            return RobotState(t, x[:7], x[7:14], x[14:21], wrench, "world",
                              tau_applied=x[21:28])
        x = _array(s.q + s.dq + s.tau_J + s.tau_J_d, _FLOAT)
        q, v, tau_J = x[:7], x[7:14], x[14:21]
        if force == "observer":
            wrench = self._observer(q, v, tau_J, step)
        else:
            wrench = None if force is None else np.asarray(force(t, q, v), dtype=float)
        return RobotState(t, q, v, tau_J, wrench, "world", tau_applied=x[21:28])

    def write(self, tau) -> None:
        """Send τ (7,) [N m], without gravity (the robot adds it), for the next 1 ms."""
        cmd = self._cmd  # one command object, refilled (writeOnce copies it)
        cmd.tau_J = tau.tolist()
        try:
            w0 = _clock()
            self._ctrl.writeOnce(cmd)
            self.write_times.append(_clock() - w0)
        except self._errors as exc:
            self._ctrl, self._pending = None, False
            raise self._failure(exc) from exc
        self._last = tau
        self._pending = False

    def _failure(self, exc) -> HardwareError:
        """The HardwareError of a failed readOnce or writeOnce."""
        closed = ""
        # (it exits right after waking the receive: a network error waits a moment for it)
        wait = 0.05 if isinstance(exc, self._plf.NetworkException) else 0.0
        if self._watchdog is not None and self._watchdog.fired(wait):
            closed = (" (the robot closed its connection; kdgc's connection watchdog ended "
                      "libfranka's wait for the state)")
        return HardwareError(f"the Franka at {self.address!r} failed: {type(exc).__name__}: "
                             f"{exc}{closed}", t=self._t)

    def stop(self) -> None:
        """End the torque control: the last torque again, with ``motion_finished`` (the
        robot then holds its position with its own controller)."""
        ctrl, self._ctrl = self._ctrl, None
        if ctrl is None:
            return
        if not self._pending:  # libfranka expects a command after every read
            ctrl.readOnce()
        cmd = self._plf.Torques(np.asarray(self._last, dtype=float).tolist())
        cmd.motion_finished = True
        ctrl.writeOnce(cmd)
        self._pending = False

    def read_once(self) -> RobotState:
        """One state outside a run (no control), t = 0; its wrench −O_F_ext_hat_K, or with
        ``force="observer"`` the observer's static estimate (the arm taken at rest)."""
        s = self._franka.read_once()
        q, tau_J = np.array(s.q), np.array(s.tau_J)
        wrench = (self._observer.static(q, tau_J) if self._observer is not None
                  else -np.array(s.O_F_ext_hat_K))
        return RobotState(0.0, q, np.array(s.dq), tau_J, wrench, "world")

    def close(self) -> None:
        """Disconnect (the robot accepts one client at a time); the object is unusable
        after it."""
        if self._ctrl is not None:
            try:
                self.stop()
            except self._errors:
                pass
        if self._watchdog is not None:
            self._stop_watchdog()
        if self._latency is not None:  # (the system's own idle states again)
            self._latency.close()
            self._latency = None
        self._ctrl, self._franka = None, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self) -> dict:
        """The interface (kept in ``SimulationResult.meta``)."""
        return {"interface": "franka", "address": self.address,
                "force": self.force if isinstance(self.force, str | None) else "callable",
                "realtime": self.realtime, "model_check": self.model_check,
                "cpu_latency": self.cpu_latency, "wait": self.wait,
                "gravity": "kdgc's model" if self.gravity_model is None else
                           f"given ({self.gravity_model.name or 'a pinocchio.Model'})",
                "watchdog": self._watchdog is not None}

    def __repr__(self):
        return f"Franka({self.address!r}, robot={self.robot.name!r}, force={self.force!r})"
