"""The connection watchdog of :class:`kdgc.hardware.Franka`: a robot whose connection
closes mid-run is an error within milliseconds, not after libfranka's 1 s receive timeout.

libfranka waits for each state in a blocking UDP receive with a fixed 1 s timeout
(``Network``'s ``udp_timeout``, which neither libfranka's ``Robot`` nor pylibfranka
exposes), and pylibfranka's ``readOnce`` holds the GIL meanwhile, so no Python thread can
run. A signal does not help either: Poco's receive retries on EINTR, and a periodic
SIGALRM restarts the 1 s timeout each time (the receive never times out at all), while
Python's handler waits for the call to return.

The watchdog is another process, started with duplicates of libfranka's two sockets
(the TCP connection to the robot, the UDP socket of the states): it sleeps in ``poll()``
on the TCP socket until the robot closes it (FIN: POLLRDHUP; a reset: POLLHUP/POLLERR),
then shuts the UDP socket's reading side down, which wakes the blocked receive: libfranka
raises ``NetworkException`` ("UDP receive: ...") at once. It costs nothing per cycle.
It ends when its parent closes its stdin (:meth:`ConnectionWatchdog.stop`, or the
parent's exit). Linux only (the sockets are found in /proc/self/fd); elsewhere, or where
the sockets are not found, there is none and libfranka's timeout stands. A connection
lost without a close (a cable pulled) still takes libfranka's timeout.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

#: libfranka's command port (research_interface::robot::kCommandPort)
COMMAND_PORT = 1337
#: the watchdog's exit status when it fired
FIRED = 3

_SCRIPT = r"""
import select, socket, sys
tcp, udp, fired = (int(x) for x in sys.argv[1:4])
poll = select.poll()
poll.register(tcp, select.POLLRDHUP)  # POLLHUP and POLLERR are always reported
poll.register(0, select.POLLIN)  # the parent's pipe: EOF ends the watch
while True:
    events = dict(poll.poll())
    if 0 in events:
        sys.exit(0)
    if tcp in events:
        s = socket.socket(fileno=udp)
        try:
            s.shutdown(socket.SHUT_RD)  # ENOTCONN (unconnected UDP), and done all the same
        except OSError:
            pass
        s.detach()
        sys.exit(fired)
"""


def socket_fds() -> set[int] | None:
    """The file descriptors of this process's sockets, or None where /proc is not there."""
    try:
        names = os.listdir("/proc/self/fd")
    except OSError:
        return None
    fds = set()
    for name in names:
        try:
            if os.readlink(f"/proc/self/fd/{name}").startswith("socket:"):
                fds.add(int(name))
        except (OSError, ValueError):
            pass
    return fds


def libfranka_sockets(before: set[int] | None) -> tuple[int, int] | None:
    """(TCP, UDP) file descriptors of the sockets opened since ``before`` (the
    connection of a pylibfranka.Robot just built: one TCP socket to the command port,
    one UDP socket), or None unless exactly those are found."""
    after = socket_fds()
    if before is None or after is None:
        return None
    tcp, udp = [], []
    for fd in sorted(after - before):
        try:
            s = socket.socket(fileno=os.dup(fd))
        except OSError:
            continue
        try:
            if s.type == socket.SOCK_STREAM and s.getpeername()[1] == COMMAND_PORT:
                tcp.append(fd)
            elif s.type == socket.SOCK_DGRAM:
                udp.append(fd)
        except OSError:
            pass
        finally:
            s.close()  # (the duplicate)
    return (tcp[0], udp[0]) if len(tcp) == 1 and len(udp) == 1 else None


class ConnectionWatchdog:
    """The watchdog process on libfranka's sockets ``tcp``, ``udp`` (file descriptors)."""

    def __init__(self, tcp: int, udp: int):
        self.proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", _SCRIPT, str(tcp), str(udp), str(FIRED)],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            pass_fds=(tcp, udp), start_new_session=True)

    def fired(self, wait: float = 0.1) -> bool:
        """Whether it ended libfranka's wait (the robot closed the connection), waiting
        up to ``wait`` [s] for it to exit."""
        try:
            return self.proc.wait(wait) == FIRED
        except subprocess.TimeoutExpired:
            return False

    def stop(self) -> None:
        """End it (its duplicates of the sockets close: the robot sees the connection
        close when libfranka's do)."""
        proc = self.proc
        if proc.stdin is not None and not proc.stdin.closed:
            try:
                proc.stdin.close()
            except OSError:
                pass
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(2.0)
