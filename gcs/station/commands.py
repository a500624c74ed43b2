"""The station's answers to remote commands (``gcs.station.remote``): accepted or refused, with why.

Every command is answered at once; the work it starts (a flight, a landing) goes on in the
background and is reported by events and progress on the bus.

- ``start``  a mission by name or inline, checked against the station (gcs.station.catalogue),
             planned from the live positions (gcs.runtime.runner), then flown;
- ``abort``  the running mission stops and its airborne UAVs hold where they are;
- ``land``   the running mission lands its swarm; every other airborne UAV lands too;
- ``estop``  cut the motors of every UAV (the mission stops), or of one (it leaves the swarm);
- ``remove`` take a UAV out of the running swarm (the mission holds or re-forms);
- ``add``    let a UAV of the running plan that does not fly yet join;
- ``status`` the station status and the mission progress.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any, Protocol

from gcs.clock import Clock
from gcs.model.types import Event
from gcs.runtime.assembly import MissionRefused
from gcs.runtime.fleet import Fleet
from gcs.runtime.linkset import LinkSet
from gcs.runtime.runner import MissionRunner
from gcs.station.catalogue import Refusal, check_against_station, load_requested
from gcs.station.config import StationConfig
from gcs.station.remote import Command, Reply, accepted, refused

log = logging.getLogger(__name__)


class StationCore(Protocol):
    """What the commands use of ``gcs.station.service.Station``."""

    cfg: StationConfig
    clock: Clock
    fleet: Fleet
    links: LinkSet
    mode: str
    mission: MissionRunner | None
    last_mission: dict[str, Any] | None
    preparing: bool
    overruled: str | None  # set by abort/land/estop while a start is planned: it must not fly
    landing: set[str]

    def event(self, e: Event) -> None: ...
    def start_refusal(self) -> str | None: ...
    def new_run(self, spec: Any, name: str, command_id: str) -> MissionRunner: ...
    def begin(self, run: MissionRunner) -> None: ...
    def land_others(self, exclude: list[str]) -> list[str]: ...
    async def emergency_stop(self, uavs: list[str]) -> list[str]: ...
    def unknown_uav(self, uav: str) -> str | None: ...
    def status_doc(self) -> dict[str, Any]: ...


class StationCommands:
    """The ``CommandHandler`` of a ``Station``."""

    def __init__(self, station: StationCore) -> None:
        self.station = station

    async def handle_command(self, cmd: Command) -> Reply:
        log.info("command %s %s (%s)", cmd.cmd, cmd.args or "", cmd.id)
        handler = {
            "start": self.start,
            "abort": self.abort,
            "land": self.land,
            "estop": self.estop,
            "remove": self.remove,
            "add": self.add,
            "status": self.status,
        }[cmd.cmd]
        return await handler(cmd)

    async def start(self, cmd: Command) -> Reply:
        st = self.station
        reason = st.start_refusal()
        if reason is not None:
            return refused(cmd, reason)
        st.overruled = None
        st.preparing = True  # from here on, a second start is refused
        try:
            # parsing a large document takes a while: off the loop, so that nothing waits
            spec, name = await asyncio.to_thread(load_requested, cmd.args, st.cfg)
            check_against_station(
                spec,
                st.cfg,
                st.links.known_ids(),
                set(st.links.connected_ids()).__contains__,
                st.landing.__contains__,
            )
            run = st.new_run(spec, name, cmd.id)
            await run.prepare()
        except (Refusal, MissionRefused) as exc:
            return refused(cmd, str(exc))
        finally:
            st.preparing = False
        if st.mode != "idle":  # the station began to shut down while planning
            run.discard()
            return refused(cmd, f"the station is {st.mode}")
        if st.overruled is not None:  # an abort, land or estop came while it was planned
            run.discard()
            return refused(cmd, f"start overruled by {st.overruled} while it was planned")
        st.begin(run)
        plan = run.plan
        assert plan is not None  # prepared: the runner has its plan
        return accepted(
            cmd,
            mission=name,
            makespan=round(float(plan.makespan), 3),
            uavs=list(plan.uav_ids),
            log=str(run.log_path),
        )

    def _overrule(self, cmd: Command) -> bool:
        """A start being planned will not fly; True when there was one."""
        if self.station.preparing:
            if self.station.overruled is None:  # the first one is the reason
                self.station.overruled = f"{cmd.cmd} ({cmd.id})"
            return True
        return False

    async def abort(self, cmd: Command) -> Reply:
        run = self.station.mission
        if self._overrule(cmd) and run is None:
            return accepted(cmd, mission=None, action="the start being planned will not fly")
        if run is None or not run.running:
            return refused(cmd, "no mission is running (airborne UAVs already hold)")
        run.abort()
        return accepted(cmd, mission=run.name, action="hold")

    async def land(self, cmd: Command) -> Reply:
        st = self.station
        run = st.mission
        self._overrule(cmd)
        in_mission: list[str] = []
        if run is not None and run.running and run.plan is not None:
            run.land("land command")
            in_mission = list(run.plan.uav_ids)
        others = st.land_others(in_mission)
        if run is None or others:  # a running mission reports its own landing
            detail = {"reason": "land command", "uavs": others}
            st.event(Event(st.clock.now(), "land_all", detail=detail))
        return accepted(cmd, mission=run.name if run is not None else None, uavs=others)

    async def estop(self, cmd: Command) -> Reply:
        st = self.station
        uav = cmd.args.get("uav")
        run = st.mission
        if uav is None:
            self._overrule(cmd)
        if uav is not None:
            reason = st.unknown_uav(uav)
            if reason is not None:
                return refused(cmd, reason)
            if run is not None and run.running and uav in run.swarm():
                run.remove(uav, "estop")
            targets = [uav]
        else:
            if run is not None and run.running:
                run.estop()  # before the motors are cut: no setpoint follows
            targets = [u for u in st.fleet.ids if st.fleet.link_of(u) is not None]
        st.event(Event(st.clock.now(), "estop", uav, {"uavs": targets}))
        failed = await st.emergency_stop(targets)
        if failed:
            return refused(cmd, f"emergency stop failed for {', '.join(failed)}")
        return accepted(cmd, uavs=targets)

    async def remove(self, cmd: Command) -> Reply:
        st = self.station
        uav = cmd.args["uav"]
        run = st.mission
        reason = st.unknown_uav(uav)
        if reason is None:
            reason = "no mission is running" if run is None else run.remove(uav)
        if reason is not None or run is None:
            return refused(cmd, reason or "no mission is running")
        return accepted(cmd, uav=uav, on_removal=run.spec.monitor.on_removal)

    async def add(self, cmd: Command) -> Reply:
        st = self.station
        uav = cmd.args["uav"]
        reason = st.unknown_uav(uav)
        if reason is None:
            run = st.mission
            reason = "no mission is running" if run is None else run.admit(uav)
        if reason is not None:
            return refused(cmd, reason)
        return accepted(cmd, uav=uav)

    async def status(self, cmd: Command) -> Reply:
        st = self.station
        doc = st.status_doc()
        run = st.mission
        doc["progress"] = run.progress() if run is not None else st.last_mission
        return accepted(cmd, **doc)
