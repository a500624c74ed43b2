"""One Crazyflie over cflib 0.1.34: connect with a deadline, state log blocks, quiet close.

cflib has no connect timeout (``open_link`` and ``wait_for_params`` wait forever on a silent
peer) and never resends over UDP, so every wait here has a deadline. Methods block: call them
from a worker thread. Callbacks (``on_log``, ``on_lost``) run on cflib's threads.

Closing never sends cflib's ``close_link`` zero-thrust setpoint (it would cut the motors of a
vehicle that is only out of radio range): a flying vehicle keeps its high-level plan, or the
firmware's 2 s setpoint watchdog stops it.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from asyncio import Future
from collections.abc import Callable, Sequence
from typing import Any

from gcs.links.crazyflie.guard import PacketGuard

log = logging.getLogger(__name__)

MAX_BLOCK_BYTES = 26
_SIZES = {"uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "FP16": 2,
          "uint32_t": 4, "int32_t": 4, "float": 4}  # fmt: skip

# State variables in order of preference; the first available of each alternative is logged.
POSITION_VARS = (
    ("stateEstimateZ.x", "stateEstimateZ.y", "stateEstimateZ.z",
     "stateEstimateZ.vx", "stateEstimateZ.vy", "stateEstimateZ.vz"),
    ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
     "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"),
)  # fmt: skip
EXTRA_VARS = ("stateEstimate.yaw", "pm.vbat", "pm.state", "supervisor.info")

LIMIT_PARAMS = ("posCtlPid.xyVelMax", "posCtlPid.zVelMax", "posCtlPid.rLimit", "posCtlPid.pLimit")
OnLog = Callable[[str, int, dict[str, float]], None]
OnLost = Callable[[str], None]


class SessionError(Exception):
    """A connect step failed or timed out; the message names the step."""


class _LinkErrorNoise(logging.Filter):
    """cflib logs a traceback at WARNING for every lost or refused link; the link reports each
    loss in one sentence itself, so those records show only when this module logs DEBUG."""

    def filter(self, record: logging.LogRecord) -> bool:
        if str(record.msg).startswith("Got link error callback"):
            return log.isEnabledFor(logging.DEBUG)
        return True


def _init_cflib() -> None:
    import cflib.crtp

    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    noisy = logging.getLogger("cflib.crazyflie")
    if not any(isinstance(f, _LinkErrorNoise) for f in noisy.filters):
        noisy.addFilter(_LinkErrorNoise())


def first_line(message: str) -> str:
    """cflib error texts carry tracebacks; keep the sentence that matters."""
    lines = [ln.strip() for ln in str(message).splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith("Exception:"):
            return ln.removeprefix("Exception:").strip()
    return lines[0] if lines else "unknown error"


def plan_blocks(available: Callable[[str], str | None]) -> list[list[str]]:
    """Log blocks (lists of variable names) of at most 26 bytes for the state variables.

    ``available(name)`` returns the variable's C type, or None when it is not in the TOC.
    """
    chosen: list[tuple[str, int]] = []
    for group in POSITION_VARS:
        types = [available(v) for v in group]
        if all(types):
            chosen += [(v, _SIZES[t or ""]) for v, t in zip(group, types, strict=True)]
            break
    else:
        raise SessionError("the log TOC has neither stateEstimateZ nor stateEstimate position")
    for v in EXTRA_VARS:
        t = available(v)
        if t is not None:
            chosen.append((v, _SIZES[t]))
    blocks: list[list[str]] = [[]]
    used = 0
    for name, size in chosen:
        if used + size > MAX_BLOCK_BYTES:
            blocks.append([])
            used = 0
        blocks[-1].append(name)
        used += size
    return blocks


class CrazyflieSession:
    """A cflib ``Crazyflie`` for ``uri``; ``open`` connects and starts the state logs."""

    def __init__(self, uri: str, cache_dir: str | None, on_log: OnLog, on_lost: OnLost) -> None:
        self.uri = uri
        self.cache_dir = cache_dir
        self.on_log = on_log
        self.on_lost = on_lost
        self.cf: Any = None
        self.blocks: list[list[str]] = []
        self.protocol = -1
        self.log_packets = 0
        self.limits: dict[str, float] = {}  # posCtlPid.* values read at connect
        self.guard = PacketGuard(uri)  # malformed packets dropped before cflib sees them
        self.setpoints_sent = 0
        self.ping = True  # False: stop cflib's latency ping (10 packets/s) once connected
        self._opened = False
        self._closing = False
        self._failure: str | None = None
        self._connected = threading.Event()
        self._full = threading.Event()
        self._first_data = threading.Event()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------- open
    def open(self, timeout: float, period_ms: int | Callable[[int], int]) -> None:
        """Connect, read params, notify-setpoint-stop, enable HL, start logs; all by a deadline.
        ``period_ms``: the log period, or a function of the number of state log blocks."""
        _init_cflib()
        from cflib.crazyflie import Crazyflie

        deadline = time.monotonic() + timeout
        if self.cache_dir:
            os.makedirs(self.cache_dir, exist_ok=True)
        with self._lock:
            if self._closing:
                raise SessionError("closed before connecting")
            self.cf = cf = Crazyflie(rw_cache=self.cache_dir)
            cf.connected.add_callback(lambda _uri: self._connected.set())
            cf.fully_connected.add_callback(lambda _uri: self._full.set())
            cf.connection_failed.add_callback(self._on_failed)
            cf.connection_lost.add_callback(self._on_connection_lost)
            cf.open_link(self.uri)
            if cf.link is not None:
                self.guard.wrap(cf.link)
        self._wait(self._connected, deadline, timeout, "downloading the log and param TOCs")
        if not self.ping:
            cf.link_statistics.stop()  # started on connected; nothing here reads the latency
        self._wait(self._full, deadline, timeout, "reading the parameter values")
        self.protocol = int(cf.platform.get_protocol_version())
        self.limits = self._read_limits()
        cf.commander.send_notify_setpoint_stop()
        self._enable_high_level(deadline, timeout)
        self._start_logs(deadline, timeout, period_ms)
        self.guard.active = True
        self._opened = True

    def _read_limits(self) -> dict[str, float]:
        """The position controller's limits from the parameter values cflib has read."""
        out = {}
        for name in LIMIT_PARAMS:
            if self.cf.param.toc.get_element_by_complete_name(name) is None:
                continue
            try:
                value = float(self.cf.param.get_value(name))
            except (KeyError, ValueError, TypeError):
                continue
            if math.isfinite(value) and value > 0:
                out[name] = value
        return out

    def _wait(self, event: threading.Event, deadline: float, timeout: float, step: str) -> None:
        event.wait(max(0.0, deadline - time.monotonic()))
        if self._closing:
            raise SessionError("closed while connecting")
        if self._failure is not None:
            raise SessionError(f"connection failed ({self._failure})")
        if not event.is_set():
            raise SessionError(f"no answer within {timeout:g} s while {step}")

    def _on_failed(self, _uri: str, message: str) -> None:
        self._failure = first_line(message)
        self._connected.set()
        self._full.set()

    def _on_connection_lost(self, _uri: str, message: str) -> None:
        if self._closing:
            return
        if not self._opened:
            self._on_failed(_uri, message)
            return
        self.on_lost(f"link lost ({first_line(message)})")

    def _enable_high_level(self, deadline: float, timeout: float) -> None:
        cf = self.cf
        if cf.param.toc.get_element_by_complete_name("commander.enHighLevel") is None:
            return  # recent firmware: the high-level commander is always on
        done = threading.Event()

        def updated(_name: str, value: str) -> None:
            if str(value) == "1":
                done.set()

        cf.param.add_update_callback(group="commander", name="enHighLevel", cb=updated)
        cf.param.set_value("commander.enHighLevel", 1)
        self._wait(done, deadline, timeout, "enabling the high-level commander")
        cf.param.remove_update_callback(group="commander", name="enHighLevel", cb=updated)

    def _start_logs(
        self, deadline: float, timeout: float, period_ms: int | Callable[[int], int]
    ) -> None:
        from cflib.crazyflie.log import LogConfig, LogTocElement

        cf = self.cf

        def available(name: str) -> str | None:
            element = cf.log.toc.get_element_by_complete_name(name)
            return None if element is None else str(element.ctype)

        self.blocks = plan_blocks(available)
        if callable(period_ms):
            period_ms = period_ms(len(self.blocks))
        started: list[threading.Event] = []
        for k, names in enumerate(self.blocks):
            conf = LogConfig(name=f"state{k}", period_in_ms=period_ms)
            for name in names:
                conf.add_variable(name)
            ev = threading.Event()
            conf.started_cb.add_callback(lambda _c, ok, ev=ev: ev.set() if ok else None)
            conf.data_received_cb.add_callback(self._on_data)
            try:
                cf.log.add_config(conf)
            except (KeyError, AttributeError) as exc:
                raise SessionError(f"log block {names} rejected ({exc})") from None
            conf.start()
            started.append(ev)
            size = sum(LogTocElement.get_size_from_id(v.fetch_as) for v in conf.variables)
            self.guard.block_sizes[int(conf.id)] = size
        for ev in started:
            self._wait(ev, deadline, timeout, "starting the state log blocks")
        self._wait(self._first_data, deadline, timeout, "waiting for the first log data")

    def _on_data(self, timestamp: int, data: dict[str, float], conf: Any) -> None:
        if not all(math.isfinite(x) for x in data.values()):
            self.guard.drop("non-finite log value")
            return
        self.log_packets += 1
        self._first_data.set()
        try:
            self.on_log(conf.name, timestamp, data)
        except Exception:  # never let a bug stop cflib's receive thread
            log.exception("%s: log data handler failed", self.uri)

    def logs(self, name: str) -> bool:
        """Is variable ``name`` in one of the state log blocks?"""
        return any(name in block for block in self.blocks)

    # -------------------------------------------------------------- commands
    def send(self, fn: Callable[[Any], None]) -> bool:
        """Run ``fn(cf)`` if the link is up; False if it is not (closed or lost)."""
        cf = self.cf
        if cf is None or cf.link is None or self._closing:
            return False
        fn(cf)
        return True

    def send_setpoints(self, packets: Sequence[Callable[[Any], None]]) -> None:
        for fn in packets:
            if self.send(fn):
                self.setpoints_sent += 1

    # ------------------------------------------------------------------ close
    def close(self) -> None:
        """Close the link without cflib's zero-thrust setpoint; idempotent, blocks up to ~1 s."""
        with self._lock:
            self._closing = True
            cf, self.cf = self.cf, None
        self._connected.set()
        self._full.set()
        self._first_data.set()
        if cf is None:
            return
        incoming = getattr(cf, "incoming", None)
        if incoming is not None:
            incoming.stop()
        link = cf.link
        try:
            if link is not None:
                link.close()  # joins the driver's receive thread (<= 1 s)
        except Exception as exc:  # a driver that failed to close must not stop the others
            log.debug("%s: closing the driver: %s", self.uri, exc)
        if incoming is not None and incoming.is_alive():
            incoming.join(timeout=1.5)
        cf.link = None
        try:
            cf.disconnected.call(self.uri)
        except Exception as exc:
            log.debug("%s: disconnect callbacks: %s", self.uri, exc)


def ignore(*_args: Any) -> None:
    """A callback that does nothing (a probe session's logs and losses)."""
    return None


def retrieve(fut: Future[Any]) -> None:
    """Mark an abandoned connect's outcome as seen (no 'never retrieved' warnings)."""
    if not fut.cancelled():
        fut.exception()


def close_later(session: CrazyflieSession) -> None:
    """Close a failed session in the background (cflib may take a second)."""
    threading.Thread(
        target=session.close, name=f"crazyflie-close {session.uri}", daemon=True
    ).start()


def default_cache_dir() -> str:
    """Where cflib's TOC cache goes by default (the user's cache directory)."""
    import platformdirs

    return str(platformdirs.user_cache_dir("swarm-gcs")) + "/cflib-toc"
