"""The mission runner: links up, plan from live positions, fly the control loop, land, report.

``fly(spec, link_uris, clock, log_dir, seed)`` builds the links through the registry, connects
them concurrently, waits until every vehicle of the mission's fleet reports, plans from the
live positions, flies the plan with a ``ControlLoop`` (monitors, Tra-Coll, flight log), injects
the mission's simulator ``faults`` at their times into ``sim://`` links, and returns a
``FlightReport``. Cancelling it (Ctrl-C) lands every vehicle before the links close.
``run_mission`` does the same over a ``Fleet`` whose links are already connected (the daemon's
case). Library code: nothing is printed; progress goes to ``on_event``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs.clock import Clock
from gcs.control import ControlLoop, LoopResult
from gcs.fleet import Fleet
from gcs.flight_report import FlightReport, make_report
from gcs.links.base import Link, LinkError, LinkOptions
from gcs.links.registry import open_link
from gcs.recorder import Recorder
from gcs.types import Event, Vec3

__all__ = [
    "FlightError",
    "FlightReport",
    "apply_faults",
    "build_links",
    "checked_plan",
    "connect_links",
    "fly",
    "live_starts",
    "log_header",
    "make_loop",
    "make_report",
    "plan_summary",
    "run_mission",
    "wait_for_fleet",
]

log = logging.getLogger(__name__)

DEFAULT_LINK = "sim://"
GROUND_TOLERANCE = 0.05  # m: a vehicle this close to the floor is on the ground


class FlightError(RuntimeError):
    """The flight could not start (links, fleet, plan): one sentence naming the problem."""


# -- links -------------------------------------------------------------------------------------


def _declared_count(uri: str) -> int | None:
    """How many vehicles a URI names, when it says; else None.

    ``sim://?n=3``; a Crazyflie list or range (``udp://127.0.0.1:19850-19854``: 5); a MAVLink
    URI with ``?n=3`` (or ``expect=3``, or ``sysids=1,2,3``).
    """
    from urllib.parse import parse_qsl

    from gcs.links.registry import check_uri

    scheme = check_uri(uri)
    if scheme == "sim":
        from gcs.links.loopback import parse_sim_uri

        n = parse_sim_uri(uri).get("n")
        return int(n) if n is not None else None
    if scheme in ("radio", "usb", "udp"):
        from gcs.links.crazyflie_uri import parse_crazyflie_uri

        return len(parse_crazyflie_uri(uri)[0])
    query = dict(parse_qsl(uri.partition("?")[2]))
    for key in ("n", "expect"):
        if key in query:
            try:
                return int(query[key])
            except ValueError:
                raise ValueError(f"{key}={query[key]!r} in {uri!r} is not a whole number") from None
    if query.get("sysids"):
        return len([s for s in query["sysids"].split(",") if s.strip()])
    return None


def build_links(
    spec: Any,
    uris: Sequence[str],
    clock: Clock,
    *,
    seed: int = 0,
    telemetry_hz: float = 50.0,
) -> list[Link]:
    """One adapter per URI; the mission's vehicles are split over them in file order.

    A URI that declares its count (``sim://?n=3``) takes that many ids; one URI without a count
    takes the rest. Simulator links get the mission's start positions. The joining UAV of an
    ``add_uav`` mission is placed on a simulator link from the start, unless a fault ``add``
    makes it appear later.
    """
    if not uris:
        raise FlightError("no link URI given")
    ids = list(spec.ids)
    starts = {u.id: u.start for u in spec.fleet}
    added = {f.uav for f in spec.faults if f.kind == "add"}
    joiner = getattr(spec.task, "id", None) if spec.type == "add_uav" else None
    if joiner is not None and joiner not in added:
        ids.append(joiner)
        starts[joiner] = spec.task.start
    try:
        counts = [_declared_count(u) for u in uris]
    except ValueError as exc:
        raise FlightError(str(exc)) from None
    open_slots = [i for i, c in enumerate(counts) if c is None]
    if len(open_slots) > 1:
        raise FlightError(
            "with several links, all but one must say how many vehicles they carry "
            f"(e.g. sim://?n=3); got {list(uris)}"
        )
    fixed = sum(c for c in counts if c is not None)
    if fixed > len(ids) or (not open_slots and fixed != len(ids)):
        raise FlightError(f"the links carry {fixed} vehicles but the mission has {len(ids)}")
    links: list[Link] = []
    k = 0
    for uri, count in zip(uris, counts, strict=True):
        take = count if count is not None else len(ids) - fixed
        mine = ids[k : k + take]
        k += take
        sim = uri.startswith("sim:")
        options = LinkOptions(
            ids=mine,
            starts=[starts[u] for u in mine] if sim else None,
            telemetry_hz=telemetry_hz,
            # the mission's removal detector judges silence first; the link's verdict follows
            lost_after=max(1.0, 2.0 * spec.monitor.telemetry_timeout),
            seed=seed,
        )
        try:
            links.append(open_link(uri, clock, options))
        except (ValueError, ImportError) as exc:
            raise FlightError(str(exc)) from None
    return links


async def connect_links(links: Sequence[Link], fleet: Fleet) -> None:
    """Connect every link concurrently, each bounded by its connect timeout."""

    async def one(link: Link) -> None:
        try:
            async with asyncio.timeout(link.options.connect_timeout):
                await link.connect(fleet.sink_for(link))
        except TimeoutError:
            raise FlightError(
                f"{link.uri}: no answer within {link.options.connect_timeout:g} s"
            ) from None
        except LinkError as exc:
            raise FlightError(str(exc)) from None

    try:
        async with asyncio.TaskGroup() as tg:
            for link in links:
                tg.create_task(one(link))
    except* FlightError as group:
        raise group.exceptions[0] from None


async def wait_for_fleet(fleet: Fleet, ids: Sequence[str], clock: Clock, timeout: float) -> None:
    """Until every id has reported telemetry; FlightError naming the missing ones on timeout."""
    deadline = clock.now() + timeout
    while not fleet.has_telemetry(ids):
        if clock.now() >= deadline:
            missing = [u for u in ids if not fleet.has_telemetry([u])]
            raise FlightError(
                f"vehicles {', '.join(missing)} sent no telemetry within {timeout:g} s"
            )
        await clock.sleep(0.05)


# -- the mission -------------------------------------------------------------------------------


def with_seed(spec: Any, seed: int | None) -> Any:
    """The mission with its solver seed replaced (None: unchanged)."""
    if seed is None or seed == spec.solver.seed:
        return spec
    return dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, seed=seed))


def make_loop(
    spec: Any,
    plan: Any,
    fleet: Fleet,
    clock: Clock,
    *,
    rate: float = 50.0,
    recorder: Recorder | None = None,
    on_event: Callable[[Event], None] | None = None,
) -> ControlLoop:
    """A ControlLoop wired with the mission's monitors and re-planner."""
    from gcs.monitor.health import HealthMonitor
    from gcs.monitor.removal import RemovalDetector
    from gcs.monitor.tracoll import TraColl
    from gcs.planner.missions import replan

    mon = spec.monitor
    ids = list(plan.uav_ids)
    removal = RemovalDetector(
        ids, mon.cp, mon.telemetry_timeout, mon.sm, mon.deviation_time, v_max=spec.limits.v_max
    )
    tracoll = TraColl(
        mon.sm,
        spec.limits.safety,
        spec.arena,
        gain=1.0,
        max_correction=0.5 * spec.limits.v_max,
        ids=ids,
    )
    health = HealthMonitor(ids)

    def do_replan(p: Any, t: float, live: Any, members: Sequence[str]) -> Any:
        return replan(spec, p, t, live, members)

    return ControlLoop(
        fleet,
        clock,
        plan,
        rate=rate,
        removal=removal,
        tracoll=tracoll,
        health=health,
        recorder=recorder,
        replan=do_replan,
        on_removal=mon.on_removal,
        window_tol=mon.sm,
        land_duration=spec.timing.landing,
        on_event=on_event,
    )


async def apply_faults(spec: Any, loop: ControlLoop, fleet: Fleet, clock: Clock) -> None:
    """Apply the mission's faults at their mission times to the simulator links."""
    from gcs.links.loopback import LoopbackLink

    sims = [lk for lk in fleet.links if isinstance(lk, LoopbackLink)]
    for fault in sorted(spec.faults, key=lambda f: f.at):
        await clock.sleep_until(loop.t0 + fault.at)
        if fault.kind == "add":
            link = sims[0] if sims else None
        else:
            owner = fleet.link_of(fault.uav) if fault.uav in fleet else None
            link = owner if isinstance(owner, LoopbackLink) else None
        if link is None:
            log.warning("fault %s on %s skipped: not on a simulator link", fault.kind, fault.uav)
            continue
        params = {
            k: v
            for k, v in (
                ("to", fault.to),
                ("accel", fault.accel),
                ("duration", fault.duration),
                ("pos", fault.pos),
            )
            if v is not None
        }
        link.inject(fault.kind, fault.uav, **params)
        loop.note(Event(clock.now() - loop.t0, "fault", fault.uav, {"kind": fault.kind, **params}))


def plan_summary(plan: Any) -> dict[str, Any]:
    """The plan's JSON without the solvers' wall-clock timings (logs stay reproducible)."""
    doc: dict[str, Any] = plan.to_json()
    for a in doc.get("assignments", []):
        a.pop("elapsed", None)
    return doc


def live_starts(spec: Any, fleet: Fleet, tol: float = 0.02) -> dict[str, Vec3]:
    """Measured positions of the mission's vehicles, as plan starts.

    Estimate noise must not put a vehicle outside the arena: a vehicle near the floor is put
    on it, and one a little (``tol``) outside a wall is put on the wall.
    """
    arena = spec.arena
    lo = np.array([arena.xmin, arena.ymin, arena.zmin])
    hi = np.array([arena.xmax, arena.ymax, arena.zmax])
    snap = fleet.snapshot()
    out: dict[str, Vec3] = {}
    for u in spec.uav_ids:
        if u not in fleet or not fleet.has_telemetry([u]):
            continue
        p = snap.pos[fleet.index(u)].copy()
        if p[2] <= arena.zmin + GROUND_TOLERANCE:
            p[2] = arena.zmin
        near = (p >= lo - tol) & (p <= hi + tol)
        p = np.where(near, np.clip(p, lo, hi), p)
        out[u] = (float(p[0]), float(p[1]), float(p[2]))
    return out


def checked_plan(spec: Any, live: dict[str, Vec3]) -> Any:
    """The mission planned from live positions; FlightError if it cannot be or fails a check."""
    from gcs.planner.missions import plan as make_plan

    try:
        plan = make_plan(spec, live)
    except ValueError as exc:
        raise FlightError(f"cannot plan from the live positions: {exc}") from None
    if not plan.checks.ok:
        failed = "; ".join(f"{c.name}: {c.detail}" for c in plan.checks.failed())
        raise FlightError(f"the plan from the live positions fails its checks ({failed})")
    return plan


def log_header(
    spec: Any, plan: Any, rate: float, name: str, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The flight log's header: what was flown, with which settings, and the plan."""
    return {
        "mission": name,
        "type": spec.type,
        "source": spec.source,
        "seed": spec.solver.seed,
        "rate": rate,
        "safety": spec.limits.safety,
        "sm": spec.monitor.sm,
        "arena": dataclasses.asdict(spec.arena),
        **(extra or {}),
        "plan": plan_summary(plan),
    }


async def run_mission(
    spec: Any,
    fleet: Fleet,
    clock: Clock,
    *,
    log_dir: str | Path | None = None,
    rate: float = 50.0,
    seed: int | None = None,
    inject_faults: bool = True,
    on_event: Callable[[Event], None] | None = None,
    on_start: Callable[[ControlLoop], None] | None = None,
    wait_timeout: float = 10.0,
) -> FlightReport:
    """Fly ``spec`` with the (connected) ``fleet``: plan from live positions, run, report."""
    spec = with_seed(spec, seed)
    await wait_for_fleet(fleet, spec.ids, clock, wait_timeout)
    plan = checked_plan(spec, live_starts(spec, fleet))

    recorder: Recorder | None = None
    log_path: Path | None = None
    if log_dir is not None:
        log_path = Path(log_dir) / f"{Path(spec.source).stem or 'mission'}.jsonl"
        name = spec.name or Path(spec.source).stem
        recorder = Recorder(log_path, log_header(spec, plan, rate, name))
    loop = make_loop(spec, plan, fleet, clock, rate=rate, recorder=recorder, on_event=on_event)
    try:
        result = await _fly(spec, loop, fleet, clock, inject_faults, on_start)
    except LinkError as exc:
        raise FlightError(str(exc)) from None
    finally:
        if recorder is not None:
            recorder.close()
    return make_report(spec, result, log_path)


async def _fly(
    spec: Any,
    loop: ControlLoop,
    fleet: Fleet,
    clock: Clock,
    inject_faults: bool,
    on_start: Callable[[ControlLoop], None] | None,
) -> LoopResult:
    async def faults() -> None:
        await loop.started.wait()
        await apply_faults(spec, loop, fleet, clock)

    try:
        async with asyncio.TaskGroup() as tg:
            run = tg.create_task(loop.run())
            if on_start is not None:
                on_start(loop)
            if inject_faults and spec.faults:
                task = tg.create_task(faults())
                run.add_done_callback(lambda _: task.cancel())
        return run.result()
    except asyncio.CancelledError:
        with contextlib.suppress(Exception):
            await asyncio.shield(loop.land_now("cancelled"))
        raise
    except BaseExceptionGroup as group:
        if len(group.exceptions) == 1:
            raise group.exceptions[0] from None
        raise


async def fly(
    spec: Any,
    link_uris: Sequence[str] | None,
    clock: Clock,
    log_dir: str | Path | None = None,
    seed: int | None = None,
    *,
    rate: float = 50.0,
    on_event: Callable[[Event], None] | None = None,
    on_start: Callable[[ControlLoop], None] | None = None,
) -> FlightReport:
    """Fly a mission end to end over ``link_uris`` (default ``sim://``); see the module doc."""
    uris = list(link_uris) if link_uris else [DEFAULT_LINK]
    sim_seed = spec.solver.seed if seed is None else seed
    links = build_links(spec, uris, clock, seed=sim_seed, telemetry_hz=max(rate, 20.0))
    fleet = Fleet()
    try:
        await connect_links(links, fleet)
        return await run_mission(
            spec,
            fleet,
            clock,
            log_dir=log_dir,
            rate=rate,
            seed=seed,
            on_event=on_event,
            on_start=on_start,
            wait_timeout=max(lk.options.connect_timeout for lk in links),
        )
    finally:
        for link in links:
            with contextlib.suppress(Exception):
                await link.close()
