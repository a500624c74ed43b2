"""Flight log: every tick's reference, state and command, and every event, as JSON Lines.

One JSON object per line (the format is documented in docs/flightlog.md):

- line 1: ``{"type": "header", "format": "gcs-flightlog", "version": 1, "meta": {...}}``
- per recorded tick: ``{"type": "tick", "t": .., "ids": [..], "ref": [[x, y, z], ..],
  "pos": [..], "cmd": [..], "active": [true, ..]}`` (NaN is written as ``null``)
- per event: ``{"type": "event", "t": .., "kind": "..", "uav": "..", "detail": {..}}``
- at a clean close: ``{"type": "end", "t": .., "ticks": N, "events": M}``

The file is only appended to and every line is flushed whole, so a crash leaves complete lines
and at worst one truncated last line, which ``load_log`` skips. The output is deterministic:
no wall-clock time unless ``wallclock=True`` puts one in the header.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import errno
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.model.types import Event
from gcs.runtime.logfile import open_log_writer, read_log_text

log = logging.getLogger(__name__)

FORMAT = "gcs-flightlog"
VERSION = 1

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def to_jsonable(value: Any, where: str = "value") -> Any:
    """Plain JSON data from numpy scalars/arrays, tuples, enums, paths, dataclasses (their
    fields) and objects with ``to_json()``; NaN and infinities become None."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist(), where)
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        items = sorted(value) if isinstance(value, set | frozenset) else value
        return [to_jsonable(v, f"{where}[{i}]") for i, v in enumerate(items)]
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        return to_jsonable(fields, where)
    if hasattr(value, "to_json"):
        return to_jsonable(value.to_json(), where)
    if hasattr(value, "value") and isinstance(value.value, str | int | float):  # enums
        return to_jsonable(value.value, where)
    raise ValueError(f"{where} of type {type(value).__name__} cannot be written to a flight log")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def _row_format(n: int, decimals: int) -> str:
    """printf template of an (n, 3) array as a JSON list of [x, y, z] lists."""
    row = ",".join([f"%.{decimals}f"] * 3)
    return "[" + ",".join([f"[{row}]"] * n) + "]"


def _numbers(arr: FloatArray, template: str) -> str:
    """An (n, 3) array as JSON text in fixed-point notation, NaN and infinities as null."""
    text = template % tuple(arr.ravel().tolist())
    if "n" in text:  # nan, inf, -inf (the only letters fixed-point output can hold)
        text = text.replace("-inf", "null").replace("inf", "null").replace("nan", "null")
    return text


def flight_log_path(
    log_dir: Path, name: str, *, unique: bool = False, suffix: str = ".jsonl"
) -> Path:
    """Where the flight log of mission ``name`` goes (``suffix``: ".jsonl", or ".jsonl.gz" for
    a compressed log). ``unique=False`` (``gcs fly``): ``<log_dir>/<name><suffix>``, replaced
    by the next flight of the same file, a path a script can know in advance; ``unique=True``
    (the station, which keeps every flight): ``<log_dir>/<UTC time>-<name><suffix>``, never
    reused."""
    if not unique:
        return log_dir / f"{name}{suffix}"
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
    path = log_dir / f"{stamp}-{name}{suffix}"
    k = 2
    while path.exists():
        path = log_dir / f"{stamp}-{name}-{k}{suffix}"
        k += 1
    return path


class Recorder:
    """Writes one flight log (JSON Lines); see the module docstring for the format."""

    def __init__(
        self,
        path: str | Path,
        header: Mapping[str, Any],
        *,
        wallclock: bool = False,
        decimals: int = 4,
        every: int = 1,
    ) -> None:
        if every < 1:
            raise ValueError(f"recorder 'every' must be a positive number of ticks, got {every}")
        self.path = Path(path)
        if not 0 <= decimals <= 9:
            raise ValueError(f"recorder 'decimals' must be 0..9, got {decimals}")
        self.decimals = int(decimals)
        self._templates: dict[int, str] = {}
        self.every = int(every)
        self.ticks = 0
        self.events = 0
        self._calls = 0
        self._t_last: float | None = None
        first: dict[str, Any] = {"type": "header", "format": FORMAT, "version": VERSION}
        if wallclock:
            first["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        first["meta"] = to_jsonable(dict(header), "header")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.degraded: str | None = None  # why recording stopped mid-flight (disk full ...)
        self._f: IO[str] | None = open_log_writer(self.path)  # .jsonl.gz: compressed
        try:  # an error here is the caller's to refuse the flight with
            self._f.write(_dumps(first) + "\n")
            self._f.flush()
        except OSError:
            with contextlib.suppress(OSError):
                self._f.close()
            self._f = None
            raise

    def _write(self, line: str) -> None:
        if self._f is None:
            if self.degraded is not None:
                return  # recording stopped: the flight goes on without its log
            raise ValueError(f"flight log {self.path} is closed")
        try:
            self._f.write(line + "\n")
            self._f.flush()
        except OSError as exc:
            self._degrade(exc)

    def _degrade(self, exc: OSError) -> None:
        """Stop recording after a write error: one error logged, the flight is not disturbed."""
        name = errno.errorcode.get(exc.errno or 0, "") if exc.errno else ""
        why = exc.strerror or str(exc) or type(exc).__name__
        self.degraded = f"flight log {self.path} stopped after {self.ticks} ticks: {why}" + (
            f" ({name})" if name else ""
        )
        log.error("%s; the flight goes on without recording", self.degraded)
        f, self._f = self._f, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()

    @property
    def closed(self) -> bool:
        return self._f is None

    def tick(
        self,
        t: float,
        ids: Sequence[str],
        ref_pos: ArrayLike,
        pos: ArrayLike,
        cmd_pos: ArrayLike,
        active: ArrayLike,
    ) -> None:
        """Record one control tick (every ``every``-th call is written, the first always)."""
        self._calls += 1
        if (self._calls - 1) % self.every:
            return
        n = len(ids)
        if len(set(ids)) != n:
            raise ValueError("tick ids must be distinct UAV ids")
        arrays = []
        for name, value in (("ref_pos", ref_pos), ("pos", pos), ("cmd_pos", cmd_pos)):
            arr = np.asarray(value, dtype=float)
            if arr.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3) for {n} ids, got {arr.shape}")
            arrays.append(arr)
        act = np.asarray(active, dtype=bool)
        if act.shape != (n,):
            raise ValueError(f"active must have shape ({n},) for {n} ids, got {act.shape}")
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"tick time must be finite, got {t}")
        template = self._templates.get(n)
        if template is None:
            template = self._templates.setdefault(n, _row_format(n, self.decimals))
        ref, p, cmd = (_numbers(a, template) for a in arrays)
        line = (
            f'{{"type":"tick","t":{_dumps(round(t, 6))},"ids":{_dumps([str(i) for i in ids])},'
            f'"ref":{ref},"pos":{p},"cmd":{cmd},"active":{_dumps(act.tolist())}}}'
        )
        self._write(line)
        self.ticks += 1
        self._t_last = t

    def event(self, event: Event) -> None:
        """Record one event (always written)."""
        record = {
            "type": "event",
            "t": to_jsonable(round(float(event.t), 6)),
            "kind": event.kind,
            "uav": event.uav,
            "detail": to_jsonable(event.detail, f"event {event.kind!r} detail"),
        }
        self._write(_dumps(record))
        self.events += 1

    def close(self) -> None:
        """Write the end line and close the file (idempotent)."""
        if self._f is None:
            return
        end = {"type": "end", "t": self._t_last, "ticks": self.ticks, "events": self.events}
        self._write(_dumps(end))
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError as exc:  # the last buffered bytes could not be written
                self._f = f
                self._degrade(exc)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass
class FlightLog:
    """A loaded flight log on a fixed roster: UAVs absent from a tick are NaN / not active."""

    path: Path
    header: dict[str, Any]  # the ``meta`` the recorder was given
    times: FloatArray  # (T,)
    ids: tuple[str, ...]  # roster, in order of first appearance
    ref: FloatArray  # (T, n, 3)
    pos: FloatArray  # (T, n, 3)
    cmd: FloatArray  # (T, n, 3)
    active: BoolArray  # (T, n)
    present: BoolArray  # (T, n): the UAV was in that tick's ids
    events: list[Event] = field(default_factory=list)
    complete: bool = False  # the end line was written (clean close)
    truncated: bool = False  # a partial last line was skipped
    created: str | None = None  # wall-clock creation time, if the recorder was asked for it

    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, uav: str) -> int:
        try:
            return self.ids.index(uav)
        except ValueError:
            raise ValueError(f"UAV {uav!r} is not in the flight log {self.path}") from None

    def events_of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]


def _array(rows: list[Any], k: int, where: str) -> FloatArray:
    arr = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    if arr.shape != (k, 3):
        raise ValueError(f"{where} must hold {k} [x, y, z] rows, got shape {arr.shape}")
    return arr


def load_log(path: str | Path) -> FlightLog:
    """Read a flight log written by ``Recorder``; a truncated last line is skipped."""
    path = Path(path)
    try:
        text = read_log_text(path)  # plain or .jsonl.gz
    except OSError as exc:
        raise ValueError(f"cannot read flight log {path}: {exc.strerror}") from None
    lines = [(no, line) for no, line in enumerate(text.split("\n"), 1) if line.strip()]
    records: list[dict[str, Any]] = []
    truncated = False
    for k, (no, line) in enumerate(lines):
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict):
                raise ValueError("not an object")
        except ValueError:
            if k == len(lines) - 1:
                truncated = True
                log.warning("%s: skipping the truncated last line %d", path, no)
                break
            raise ValueError(f"{path}: line {no} is not a JSON object (corrupt log)") from None
        rec["_line"] = no
        records.append(rec)
    if not records or records[0].get("type") != "header" or records[0].get("format") != FORMAT:
        raise ValueError(f"{path} is not a flight log (no '{FORMAT}' header on its first line)")
    head = records[0]
    if head.get("version") != VERSION:
        raise ValueError(f"{path}: flight log version {head.get('version')!r} is not {VERSION}")

    ticks = [r for r in records if r.get("type") == "tick"]
    roster: dict[str, int] = {}
    for r in ticks:
        for uav in r["ids"]:
            roster.setdefault(uav, len(roster))
    T, n = len(ticks), len(roster)
    times = np.empty(T)
    ref = np.full((T, n, 3), np.nan)
    pos = np.full((T, n, 3), np.nan)
    cmd = np.full((T, n, 3), np.nan)
    active = np.zeros((T, n), dtype=bool)
    present = np.zeros((T, n), dtype=bool)
    for k, r in enumerate(ticks):
        where = f"{path}: line {r['_line']}"
        try:
            cols = np.array([roster[u] for u in r["ids"]], dtype=int)
            m = len(cols)
            times[k] = float(r["t"])
            ref[k, cols] = _array(r["ref"], m, f"{where} 'ref'")
            pos[k, cols] = _array(r["pos"], m, f"{where} 'pos'")
            cmd[k, cols] = _array(r["cmd"], m, f"{where} 'cmd'")
            act = np.array(r["active"], dtype=bool)
            if act.shape != (m,):
                raise ValueError(f"{where} 'active' must hold {m} values")
            active[k, cols] = act
            present[k, cols] = True
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{where} is not a valid tick record ({exc})") from None

    events = [
        Event(t=float(r["t"]), kind=str(r["kind"]), uav=r.get("uav"), detail=r.get("detail") or {})
        for r in records
        if r.get("type") == "event"
    ]
    return FlightLog(
        path=path,
        header=head.get("meta") or {},
        times=times,
        ids=tuple(roster),
        ref=ref,
        pos=pos,
        cmd=cmd,
        active=active,
        present=present,
        events=events,
        complete=any(r.get("type") == "end" for r in records),
        truncated=truncated,
        created=head.get("created"),
    )
