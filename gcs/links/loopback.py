"""``sim://``: the in-process simulator (``sim.world.World``) behind the link protocol.

URI: ``sim://`` with optional query options, e.g. ``sim://?rate=100&noise=0.003&n=5``:

``rate``       rate of the link's task in Hz (default: the telemetry rate): world advance and
               telemetry
``dt``         the world's internal physics step in seconds (default 0.01)
``telemetry``  telemetry rate in Hz (default ``LinkOptions.telemetry_hz``)
``noise``      position-estimate noise std in metres (default the vehicle model's)
``n``          number of vehicles when ``LinkOptions.starts`` is not given (on a 1 m grid)
``seed``       world seed (default ``LinkOptions.seed``)
``arm``        ``auto`` (motion commands arm, Crazyflie-like; default) or ``explicit``
``endurance``  seconds of flight on a full battery (default the vehicle model's, 420)
``swap_after`` seconds a vehicle stands on the ground, motors off and disarmed, before a person
               swaps its battery for a full one (default 20; ``0`` or ``off``: never)
``loss``       ``UP[,DOWN]``: fractions (0..1) of lost packets, uplink (setpoints, commands) and
               downlink (telemetry); one number is both ways (default 0). Seeded (``seed``)

The world is advanced on the link's clock by its own task, and to the current clock time before
every command, so a command takes effect exactly when it is sent: with a ``SimClock`` a flight is
fast and deterministic. Telemetry of every live vehicle goes to the sink in one batch per period
(``on_telemetry_arrays``). A killed or muted vehicle's telemetry stops; after ``lost_after``
seconds of silence it is reported gone.

``faults`` is the link's fault injector (every kind of ``gcs.model.faults``); ``.world`` is
exposed for tests.

Loss: each vehicle's setpoint and each vehicle's telemetry sample is one packet, lost on its own.
A command (arm, take-off, land, go_to, stop, emergency stop) is an acknowledged exchange, as on
the radio and MAVLink links: an attempt counts when neither the command (uplink) nor its
acknowledgement (downlink) is lost; the vehicles without one get it again after
``COMMAND_RETRY`` s, at most ``COMMAND_ATTEMPTS`` times (a command whose acknowledgement was lost
has acted already, and acts again). ``lost`` counts the packets dropped each way.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import numpy as np
from numpy.typing import NDArray

from gcs.clock import Clock
from gcs.links.base import FaultInjector, Link, LinkError, LinkOptions, TelemetrySink
from gcs.model.faults import Fault, FaultKind
from gcs.model.status import status_code
from gcs.model.types import Setpoint, Vec3, VehicleLimits, VehicleStatus

log = logging.getLogger(__name__)

_OPTIONS = (
    "rate", "dt", "telemetry", "noise", "n", "seed", "arm", "endurance", "swap_after", "loss",
)  # fmt: skip
COMMAND_RETRY = 0.05  # s before a command that got no acknowledgement is sent again (loss=)
COMMAND_ATTEMPTS = 10

SWAP_AFTER = 20.0  # s on the ground before a simulated battery is swapped (sim://?swap_after=)


def parse_sim_uri(uri: str) -> dict[str, Any]:
    """Options of a ``sim://`` URI; an unknown or malformed option raises ValueError."""
    parts = urlsplit(uri)
    if parts.scheme != "sim":
        raise ValueError(f"link URI {uri!r} is not a sim:// URI")
    if parts.netloc or parts.path not in ("", "/"):
        raise ValueError(f"sim link URI {uri!r} takes no host or path, only ?options")
    out: dict[str, Any] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        if key not in _OPTIONS:
            raise ValueError(
                f"unknown option {key!r} in {uri!r}; sim:// accepts {', '.join(_OPTIONS)}"
            )
        try:
            if key in ("n", "seed"):
                out[key] = int(value)
            elif key == "arm":
                if value not in ("auto", "explicit"):
                    raise ValueError
                out[key] = value
            elif key == "swap_after" and value == "off":
                out[key] = 0.0
            elif key == "loss":
                out[key] = _loss(value)
            else:
                out[key] = float(value)
        except ValueError:
            if key == "loss":
                raise ValueError(
                    f"option loss={value!r} in {uri!r} must be a fraction 0..1 of lost packets, "
                    "or UP,DOWN: one for each way"
                ) from None
            raise ValueError(f"option {key}={value!r} in {uri!r} is not valid") from None
    for key in ("rate", "telemetry"):
        if key in out and not (math.isfinite(out[key]) and out[key] > 0):
            raise ValueError(f"option {key} in {uri!r} must be a positive rate in Hz")
    if "dt" in out and not (math.isfinite(out["dt"]) and out["dt"] > 0):
        raise ValueError(f"option dt in {uri!r} must be a positive step in seconds")
    if "noise" in out and not (math.isfinite(out["noise"]) and out["noise"] >= 0):
        raise ValueError(f"option noise in {uri!r} must be a std in metres >= 0")
    if "endurance" in out and not (math.isfinite(out["endurance"]) and out["endurance"] > 0):
        raise ValueError(f"option endurance in {uri!r} must be a positive number of seconds")
    if "swap_after" in out and not (math.isfinite(out["swap_after"]) and out["swap_after"] >= 0):
        raise ValueError(f"option swap_after in {uri!r} must be seconds >= 0 or off")
    if "n" in out and out["n"] < 1:
        raise ValueError(f"option n in {uri!r} must be at least 1")
    return out


def _loss(text: str) -> tuple[float, float]:
    """``UP[,DOWN]`` -> (uplink, downlink) fractions in [0, 1]; ValueError otherwise."""
    parts = text.split(",")
    if not 1 <= len(parts) <= 2:
        raise ValueError
    vals = [float(v) for v in parts]
    if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in vals):
        raise ValueError
    return (vals[0], vals[-1])


def _status_map() -> NDArray[np.int8]:
    """sim status codes -> gcs.model.status codes."""
    from sim.dynamics import STATUSES as SIM_STATUSES

    return np.array([status_code(s) for s in SIM_STATUSES], dtype=np.int8)


class LoopbackLink(Link):
    """In-process simulated vehicles (see the module docstring)."""

    schemes = ("sim",)
    simulated = True
    takes_off_by_setpoints = True  # the simulated autopilot follows setpoints once armed

    @classmethod
    def declared_count(cls, uri: str) -> int | None:
        n = parse_sim_uri(uri).get("n")
        return int(n) if n is not None else None

    @classmethod
    def validate_uri(cls, uri: str, options: Mapping[str, Any]) -> None:
        parse_sim_uri(uri)
        if options:
            raise ValueError(
                f"sim:// takes no adapter options (got {sorted(options)[0]!r}); "
                "its options go in the URI, e.g. sim://?noise=0.003"
            )

    @property
    def faults(self) -> FaultInjector:
        return self

    def vehicle_limits(self) -> VehicleLimits:
        from sim.dynamics import VehicleParams

        if self._world is not None:
            p = self._world.params
        else:
            p = VehicleParams(endurance=self.query.get("endurance", VehicleParams.endurance))
        return VehicleLimits(v_max=p.v_max, a_max=p.a_max, endurance=p.endurance)

    def __init__(self, uri: str, clock: Clock, options: LinkOptions | None = None) -> None:
        super().__init__(uri, clock, options)
        self.query = parse_sim_uri(uri)
        opts = self.options
        self.telemetry_hz: float = self.query.get("telemetry", opts.telemetry_hz)
        if not (math.isfinite(self.telemetry_hz) and self.telemetry_hz > 0):
            raise ValueError(f"telemetry rate of {uri!r} must be positive, got {self.telemetry_hz}")
        self.rate: float = self.query.get("rate", self.telemetry_hz)
        if opts.starts is not None:
            starts = np.asarray(opts.starts, dtype=float)
            if starts.ndim != 2 or starts.shape[1] != 3:
                raise ValueError(f"starts for {uri!r} must be (n, 3) positions")
        else:
            n = self.query.get("n", len(opts.ids) if opts.ids else 1)
            side = math.ceil(math.sqrt(n))
            starts = np.array([[float(i % side), float(i // side), 0.0] for i in range(n)])
        if opts.ids is not None:
            ids = list(opts.ids)
            if len(ids) != len(starts):
                raise ValueError(
                    f"{uri!r}: {len(ids)} vehicle ids for {len(starts)} start positions"
                )
            if len(set(ids)) != len(ids):
                raise ValueError(f"{uri!r}: vehicle ids must be unique, got {ids}")
        else:
            ids = [f"sim{i + 1}" for i in range(len(starts))]
        self._starts = starts
        self._ids: list[str] = ids
        self._index: dict[str, int] = {u: i for i, u in enumerate(ids)}
        self._world: Any = None
        self._sink: TelemetrySink | None = None
        self._task: asyncio.Task[None] | None = None
        self._t0 = 0.0
        self._silent_since: dict[int, float] = {}
        self._gone: set[int] = set()
        self._status_map = _status_map()
        self.telemetry_batches = 0
        self._loss: tuple[float, float] = self.query.get("loss", (0.0, 0.0))
        self._rng = np.random.default_rng([self.query.get("seed", opts.seed), 0x1055])
        self.lost = {"up": 0, "down": 0}  # packets dropped by the loss option, each way

    # -- lifecycle --------------------------------------------------------------------------

    @property
    def world(self) -> Any:
        """The ``sim.world.World`` (after ``connect``)."""
        if self._world is None:
            raise LinkError(f"{self.uri}: not connected")
        return self._world

    async def connect(self, sink: TelemetrySink) -> None:
        if self._world is not None:
            raise LinkError(f"{self.uri}: already connected")
        from sim.dynamics import VehicleParams
        from sim.world import World

        model: dict[str, float] = {}
        if "noise" in self.query:
            model["noise_std"] = self.query["noise"]
        if "endurance" in self.query:
            model["endurance"] = self.query["endurance"]
        params = VehicleParams(**model)
        swap_after = self.query.get("swap_after", SWAP_AFTER)
        self._world = World(
            self._starts,
            params=params,
            seed=self.query.get("seed", self.options.seed),
            dt=self.query.get("dt", 0.01),
            auto_arm=self.query.get("arm", "auto") == "auto",
            swap_after=swap_after if swap_after > 0 else None,
        )
        self._sink = sink
        self._t0 = self.clock.now()
        for uav in self._ids:
            sink.on_presence(uav, True, "connected")
        self._push_telemetry()
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"sim {self.uri}")

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
            except Exception:  # pragma: no cover - logged by _run already
                pass
        self._sink = None

    def vehicles(self) -> list[str]:
        if self._world is None:
            return []
        alive = self._world.alive
        return [u for u, i in self._index.items() if alive[i] and i not in self._gone]

    async def _run(self) -> None:
        clock = self.clock
        t0 = self._t0
        step = 1.0 / self.rate
        period = 1.0 / self.telemetry_hz
        k = 0
        next_tm = t0 + period
        try:
            while True:
                k += 1
                deadline = t0 + k * step
                await clock.sleep_until(deadline)
                self._sync()
                now = clock.now()
                if now >= next_tm - 1e-9:
                    self._push_telemetry()
                    next_tm = t0 + (math.floor((now - t0) / period + 1e-9) + 1) * period
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("%s: simulator task failed", self.uri)
            raise

    def _sync(self) -> None:
        """Advance the world to the link clock's now."""
        self._world.advance_to(self.clock.now() - self._t0)

    def _push_telemetry(self) -> None:
        sink, w = self._sink, self._world
        if sink is None:
            return
        now = self.clock.now()
        pos, vel, yaw, battery = w.measure()
        talking = np.asarray(w.talking)
        rows = np.flatnonzero(talking)
        if self._loss[1] > 0 and len(rows):
            kept = self._rng.random(len(rows)) >= self._loss[1]
            self.lost["down"] += int(len(rows) - kept.sum())
            rows = rows[kept]
            talking = np.zeros_like(talking)
            talking[rows] = True  # heard: a vehicle whose every sample is lost falls silent
        for i in np.flatnonzero(~talking):
            since = self._silent_since.setdefault(int(i), now)
            if i not in self._gone and now - since >= self.options.lost_after:
                self._gone.add(int(i))
                sink.on_presence(self._ids[i], False, "no telemetry")
        for k in [k for k in self._silent_since if talking[k]]:  # a muted radio talks again
            del self._silent_since[k]
            self._gone.discard(k)
        if len(rows) == 0:
            return
        status = self._status_map[w.status_codes()[rows]]
        ids = [self._ids[i] for i in rows] if len(rows) < len(self._ids) else self._ids
        self.telemetry_batches += 1
        sink.on_telemetry_arrays(ids, now, pos[rows], vel[rows], yaw[rows], battery[rows], status)

    # -- commands ---------------------------------------------------------------------------

    def _rows(self, ids: Sequence[str]) -> NDArray[np.intp]:
        if self._world is None:
            raise LinkError(f"{self.uri}: not connected")
        try:
            return np.array([self._index[u] for u in ids], dtype=np.intp)
        except KeyError as exc:
            raise LinkError(f"{self.uri}: no vehicle {exc.args[0]!r} on this link") from None

    async def _command(
        self, rows: NDArray[np.intp], act: Callable[[NDArray[np.intp]], None]
    ) -> None:
        """``act(k)`` for the indices ``k`` into ``rows`` that the command reaches, again for
        those whose acknowledgement did not come back (see Loss in the module docstring)."""
        up, down = self._loss
        todo = np.arange(len(rows))
        for attempt in range(COMMAND_ATTEMPTS):
            if attempt:
                await self.clock.sleep(COMMAND_RETRY)
            self._sync()
            if up == 0 and down == 0:
                act(todo)
                return
            got = self._rng.random(len(todo)) >= up
            acked = got & (self._rng.random(len(todo)) >= down)
            self.lost["up"] += int(len(todo) - got.sum())
            self.lost["down"] += int(got.sum() - acked.sum())
            if got.any():
                act(todo[got])
            todo = todo[~acked]
            if len(todo) == 0:
                return
        names = ", ".join(self._ids[int(rows[k])] for k in todo)
        raise LinkError(
            f"{self.uri}: no acknowledgement from {names} after {COMMAND_ATTEMPTS} attempts"
        )

    async def arm(self, ids: Sequence[str]) -> None:
        rows = self._rows(ids)
        await self._command(rows, lambda k: self._world.arm(rows[k]))

    async def disarm(self, ids: Sequence[str]) -> None:
        rows = self._rows(ids)
        await self._command(rows, lambda k: self._world.disarm(rows[k]))

    async def takeoff(self, ids: Sequence[str], altitude: float, duration: float) -> None:
        rows = self._rows(ids)
        if not (math.isfinite(altitude) and altitude > 0):
            raise LinkError(f"{self.uri}: take-off altitude must be > 0 m, got {altitude}")
        span = duration if duration > 0 else None
        await self._command(rows, lambda k: self._world.takeoff(rows[k], altitude, span))

    async def land(self, ids: Sequence[str], duration: float) -> None:
        rows = self._rows(ids)
        span = duration if duration > 0 else None
        await self._command(rows, lambda k: self._world.land(rows[k], span))

    async def go_to(self, targets: Mapping[str, Vec3], duration: float) -> None:
        rows = self._rows(list(targets))
        goal = np.array(list(targets.values()), dtype=float).reshape(-1, 3)
        span = duration if duration > 0 else None
        await self._command(rows, lambda k: self._world.go_to(rows[k], goal[k], span))

    def _delivered(self, n: int) -> NDArray[np.bool_] | None:
        """Which of ``n`` setpoints get through (None: all, no loss)."""
        if self._loss[0] == 0:
            return None
        got = self._rng.random(n) >= self._loss[0]
        self.lost["up"] += int(n - got.sum())
        return got

    def send_setpoints(self, setpoints: Sequence[Setpoint]) -> None:
        if not setpoints:
            return
        rows = self._rows([s.uav for s in setpoints])
        pos = np.array([s.pos for s in setpoints], dtype=float)
        vel = np.array([s.vel for s in setpoints], dtype=float)
        yaw = np.array([s.yaw for s in setpoints], dtype=float)
        got = self._delivered(len(rows))
        if got is not None:
            rows, pos, vel, yaw = rows[got], pos[got], vel[got], yaw[got]
        self._sync()
        self._world.set_position(rows, pos, vel, yaw)

    def send_setpoint_arrays(
        self,
        ids: Sequence[str],
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        yaw: NDArray[np.float64] | None = None,
    ) -> None:
        """Batched ``send_setpoints``: rows of ``pos``/``vel`` (k, 3) for ``ids``."""
        if len(ids) == 0:
            return
        rows = self._rows(ids)
        heading: Any = 0.0 if yaw is None else yaw
        got = self._delivered(len(rows))
        if got is not None:
            rows, pos, vel = rows[got], pos[got], vel[got]
            if np.ndim(heading):
                heading = np.asarray(heading)[got]
        self._sync()
        self._world.set_position(rows, pos, vel, heading)

    async def stop(self, ids: Sequence[str]) -> None:
        rows = self._rows(ids)
        await self._command(rows, lambda k: self._world.hover(rows[k]))

    async def emergency_stop(self, ids: Sequence[str]) -> None:
        rows = self._rows(ids)
        await self._command(rows, lambda k: self._world.emergency_stop(rows[k]))

    # -- faults -----------------------------------------------------------------------------

    def add_vehicle(self, pos: Vec3, uav: str | None = None) -> str:
        """A new vehicle appears at ``pos`` (on the ground if z is about 0); returns its id."""
        w = self.world
        if uav is not None and uav in self._index:
            raise LinkError(f"{self.uri}: a vehicle named {uav!r} already exists")
        self._sync()
        i = w.add_vehicle(pos)
        name = uav or f"sim{i + 1}"
        while name in self._index:
            name += "+"
        self._ids.append(name)
        self._index[name] = i
        if self._sink is not None:
            self._sink.on_presence(name, True, "added")
        self._push_telemetry()
        return name

    def inject(self, fault: Fault) -> str:
        """Apply ``fault`` now (``gcs.model.faults``); the UAV id (the new one for ``add``)."""
        if fault.kind == FaultKind.ADD:
            assert fault.pos is not None  # a Fault of kind add always has one
            return self.add_vehicle(fault.pos, fault.uav)
        i = int(self._rows([fault.uav])[0])
        self._sync()
        w = self._world
        if fault.kind == FaultKind.CARRY_AWAY:
            w.carry_away(i, np.asarray(fault.to, dtype=float), fault.speed)
        elif fault.kind == FaultKind.KILL:
            w.kill(i)
            self._silent_since[i] = self.clock.now()
        elif fault.kind == FaultKind.MUTE:
            assert fault.duration is not None
            w.mute(i, fault.duration)
            self._silent_since[i] = self.clock.now()
        elif fault.kind == FaultKind.SLOW:
            assert fault.speed is not None
            w.slow(i, fault.speed, fault.duration)
        else:
            assert fault.duration is not None
            w.gust(i, np.asarray(fault.accel, dtype=float), fault.duration)
        log.info("%s: fault %s on %s %s", self.uri, fault.kind, fault.uav, fault.params())
        return fault.uav

    def is_on_ground(self, uav: str) -> bool:
        i = int(self._rows([uav])[0])
        return bool(self.world.status(i) in (VehicleStatus.LANDED, VehicleStatus.IDLE))
