"""The store of a sweep: one SQLite file, ``DIR/sweep.sqlite``, one row per point.

Tables:

* ``meta(key, value)``: the spec (its identity as JSON, and the TOML text when it came
  from a file), its hash, the number of points, kdgc's version, the creation time;
* ``rows(idx, key, params, seed, result, session, finished)``: the point's index (the
  primary key: a point is stored at most once), a hash of (index, values, seed), its
  values and its result as JSON, the id of the client session that ran it and when.

Every row is committed on its own as its result reaches the client, so a stopped or
killed sweep keeps every finished point; :meth:`Store.put` refuses a second row for an
index.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from pathlib import Path

from kdgc.errors import ConfigurationError

FILENAME = "sweep.sqlite"
SCHEMA = 1


def _json(obj) -> str:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return {"__float__": repr(v)}
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(obj), sort_keys=True)


def _unjson(text: str):
    def hook(d):
        if set(d) == {"__float__"}:
            return float(d["__float__"])
        return d

    return json.loads(text, object_hook=hook)


def _locked(exc) -> bool:
    return isinstance(exc, sqlite3.OperationalError) and "locked" in str(exc)


def _busy(out) -> ConfigurationError:
    return ConfigurationError(f"another kdgc sweep is using '{out}' (its store is locked); "
                              f"wait for it to end, or choose another --out folder")


class Store:
    """A sweep's SQLite store in ``out`` (created when missing)."""

    def __init__(self, out, create: bool = True):
        self.out = Path(out)
        self.path = self.out / FILENAME
        if self.out.exists() and not self.out.is_dir():
            raise ConfigurationError(f"'{self.out}' is a file, not a folder; give --out a "
                                     f"folder (it is created when missing)")
        if not create and not self.path.exists():
            raise ConfigurationError(
                f"no sweep in '{self.out}' (no {FILENAME}); give the --out folder of a sweep "
                f"(kdgc sweep SPEC.toml --out DIR writes it)")
        if create:
            try:
                self.out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigurationError(f"cannot create the sweep folder '{self.out}': "
                                         f"{exc.strerror or exc}; choose a folder you can "
                                         f"write to") from exc
        try:
            self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            self.db.execute("CREATE TABLE IF NOT EXISTS rows (idx INTEGER PRIMARY KEY, "
                            "key TEXT NOT NULL, params TEXT NOT NULL, seed INTEGER NOT NULL, "
                            "result TEXT NOT NULL, session TEXT, finished REAL)")
        except sqlite3.DatabaseError as exc:
            if _locked(exc):
                raise _busy(self.out) from exc
            raise ConfigurationError(f"'{self.path}' is not a sweep store ({exc}); give "
                                     f"another --out folder or remove the file") from exc

    def close(self) -> None:
        self.db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -------------------------------------------------------------- meta
    def meta(self) -> dict:
        return {k: v for k, v in self.db.execute("SELECT key, value FROM meta")}

    def claim(self, spec, text: str | None) -> dict | None:
        """Record the spec of a new sweep, atomically: in one write transaction the
        stored spec is read and, when there is none, this one is written. Returns the
        identity stored before (None: this call wrote it), so of two clients starting in
        the same fresh folder one writes and the other sees its spec."""
        from kdgc._version import __version__

        items = {"schema": str(SCHEMA), "spec": _json(spec.identity()), "hash": spec.hash,
                 "points": str(len(spec.points())), "swept": _json(spec.swept),
                 "kdgc": __version__, "created": repr(time.time()),
                 "source": spec.source or "", "toml": text or ""}
        try:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                r = self.db.execute("SELECT value FROM meta WHERE key = 'spec'").fetchone()
                if r is None:
                    self.db.executemany("INSERT INTO meta VALUES (?, ?)", items.items())
                self.db.execute("COMMIT")
            except BaseException:
                self.db.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as exc:
            if _locked(exc):
                raise _busy(self.out) from exc
            raise
        return None if r is None else _unjson(r[0])

    def init(self, spec, text: str | None) -> None:
        """Record the spec of a new sweep (refused if the store holds one)."""
        if self.claim(spec, text) is not None:
            raise ConfigurationError(f"'{self.out}' already holds a sweep")

    def set_options(self, spec, text: str | None) -> None:
        """Store the TOML (the [plots] and [best] options) and source of a resumed sweep
        of the same points (its identity is unchanged)."""
        if text is None:
            return
        self.db.execute("BEGIN IMMEDIATE")
        self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)",
                            {"toml": text, "source": spec.source or ""}.items())
        self.db.execute("COMMIT")

    def spec_identity(self) -> dict | None:
        m = self.meta()
        return _unjson(m["spec"]) if "spec" in m else None

    # -------------------------------------------------------------- rows
    def done(self) -> set:
        return {i for (i,) in self.db.execute("SELECT idx FROM rows")}

    def count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM rows").fetchone()[0]

    def put(self, idx: int, key: str, params: dict, seed: int, result: dict,
            session: str) -> bool:
        """Store the row of point ``idx`` (committed at once). False if it is already
        stored (the row is kept, the new one dropped)."""
        try:
            cur = self.db.execute(
                "INSERT OR IGNORE INTO rows VALUES (?, ?, ?, ?, ?, ?, ?)",
                (int(idx), key, _json(params), int(seed), _json(result), session,
                 time.time()))
        except sqlite3.OperationalError as exc:
            if _locked(exc):
                raise _busy(self.out) from exc
            raise
        return cur.rowcount == 1

    def rows(self) -> list:
        """(idx, key, params, seed, result, session, finished) of every row, by index."""
        out = []
        for idx, key, params, seed, result, session, fin in self.db.execute(
                "SELECT idx, key, params, seed, result, session, finished FROM rows "
                "ORDER BY idx"):
            out.append((idx, key, _unjson(params), seed, _unjson(result), session, fin))
        return out

    def row(self, idx: int):
        r = self.db.execute("SELECT params, seed, result FROM rows WHERE idx = ?",
                            (int(idx),)).fetchone()
        if r is None:
            return None
        return _unjson(r[0]), r[1], _unjson(r[2])
