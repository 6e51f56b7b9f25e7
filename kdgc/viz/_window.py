"""Meshcat windows without (or beside) a server, the self-contained HTML, and
the server process of a live viewer (:func:`start_server`, :func:`stop_server`).

meshcat's own ``Visualizer.static_html()`` asks the zmq server for the scene,
so it needs a running server process. :class:`RecordingWindow` keeps the scene
tree in memory with the server's semantics (the last transform and object of a
node win, ``set_object`` clears the node's properties, ``delete`` drops a
subtree) and writes the same kind of page itself: the viewer's JavaScript
inlined and every drawing command embedded as base64 msgpack, decoded
synchronously in order. When a live server is attached the commands are also
forwarded to it unchanged.
"""

from __future__ import annotations

import base64
import html as _html
import os
from pathlib import Path

import umsgpack

from kdgc.errors import KdgcError


def _viewer_js() -> str:
    import meshcat

    path = Path(os.path.dirname(meshcat.__file__)) / "viewer" / "dist" / "main.min.js"
    if not path.is_file():
        raise KdgcError(f"meshcat's viewer script is missing ({path}); reinstall meshcat")
    return path.read_text(encoding="utf-8")


class _Node(dict):
    """One node of the scene tree (children in insertion order)."""

    __slots__ = ("object", "properties", "transform")

    def __init__(self):
        super().__init__()
        self.object = None
        self.properties: list[bytes] = []
        self.transform = None

    def find(self, path: list[str]) -> _Node:
        node = self
        for name in path:
            node = node.setdefault(name, _Node())
        return node

    def walk(self):
        yield self
        for child in self.values():
            yield from child.walk()


class RecordingWindow:
    """A meshcat window that records the scene (no server needed).

    Use it as ``meshcat.Visualizer(window=RecordingWindow())``.

    Args:
        live: a ``meshcat.visualizer.ViewerWindow`` connected to a running
            server to forward every command to, or None.
    """

    def __init__(self, live=None):
        self.tree = _Node()
        self.animation: bytes | None = None
        self.live = live
        self.commands_sent = 0

    @property
    def web_url(self) -> str | None:
        """URL of the live viewer, or None without a server."""
        return None if self.live is None else self.live.web_url

    def send(self, command) -> None:
        """Record (and forward) one meshcat command (anything with ``lower()``)."""
        data = command.lower()
        kind = str(data["type"])
        path_str = str(data.get("path", ""))
        packed = umsgpack.packb(data)
        path = [p for p in path_str.split("/") if p]
        if kind == "set_transform":
            self.tree.find(path).transform = packed
        elif kind == "set_object":
            node = self.tree.find(path)
            node.object = packed
            node.properties = []
        elif kind == "set_property":
            self.tree.find(path).properties.append(packed)
        elif kind == "set_animation":
            self.animation = packed
        elif kind == "delete":
            if path:
                parent = self.tree.find(path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = _Node()
                self.animation = None
        else:
            raise KdgcError(f"meshcat command '{kind}' is not supported by the recording window")
        self.commands_sent += 1
        if self.live is not None:
            sock = self.live.zmq_socket
            sock.send_multipart([kind.encode("utf-8"), path_str.encode("utf-8"), packed])
            sock.recv()

    def commands(self) -> list[bytes]:
        """The packed commands that rebuild the scene, in order (animation last)."""
        out = []
        for node in self.tree.walk():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out

    def get_scene(self, title: str = "kdgc", overlay: str = "") -> str:
        """A self-contained HTML page of the scene: plays from disk with no server.

        Args:
            title: the page title.
            overlay: HTML shown over the top-left corner (a caption, a legend).
        """
        calls = "\n".join(f'kdgcCommand("{base64.b64encode(c).decode("ascii")}");'
                          for c in self.commands())
        div = f'<div id="kdgc-overlay">{overlay}</div>' if overlay else ""
        return _PAGE.format(title=_html.escape(title), viewer_js=_viewer_js(), commands=calls,
                            overlay=div)

    def open(self):
        """Open the live viewer in the default web browser."""
        if self.live is None:
            raise KdgcError("no live viewer to open: build the scene with live=True")
        self.live.open()
        return self


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#kdgc-overlay {{ position: fixed; bottom: 8px; left: 10px; max-width: 70vw; padding: 5px 8px;
  background: rgba(255, 255, 255, 0.7); border-radius: 4px; font: 12px sans-serif;
  color: #222; pointer-events: none; }}
#kdgc-overlay .sw {{ display: inline-block; width: 12px; height: 12px; margin-right: 5px;
  vertical-align: -1px; border: 1px solid #555; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function kdgcCommand(b64) {{
  var s = atob(b64);
  var a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) {{ a[i] = s.charCodeAt(i); }}
  viewer.handle_command_bytearray(a);
}}
{commands}
</script>
</body>
</html>
"""


def start_server():
    """Start meshcat's zmq + web server as a subprocess; returns its ViewerWindow.

    The caller owns the process: stop it with :func:`stop_server`.
    """
    import threading

    from meshcat.visualizer import ViewerWindow

    try:
        window = ViewerWindow(zmq_url=None, start_server=True, server_args=[])
    except Exception as exc:  # RuntimeError from meshcat, zmq errors
        raise KdgcError(f"could not start the meshcat server: {exc}") from exc
    # the server logs every browser connection to its pipes: drain them so that a
    # long session never blocks on a full pipe
    for stream in (window.server_proc.stdout, window.server_proc.stderr):
        threading.Thread(target=_drain, args=(stream,), daemon=True).start()
    return window


def _drain(stream) -> None:
    try:
        for _ in iter(stream.readline, b""):
            pass
    except (OSError, ValueError):  # closed by stop_server
        pass


def stop_server(window) -> None:
    """Stop a server started by :func:`start_server` and close its socket."""
    proc = getattr(window, "server_proc", None)
    sock = getattr(window, "zmq_socket", None)
    if sock is not None:
        sock.close(linger=0)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    for stream in (getattr(proc, "stdout", None), getattr(proc, "stderr", None)):
        if stream is not None:
            stream.close()
