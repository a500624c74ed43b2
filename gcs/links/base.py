"""The one adapter protocol every fleet implements (simulator, Crazyflie, MAVLink).

A link owns the I/O to a set of vehicles. It pushes telemetry and presence changes into a
``TelemetrySink`` (the ``Fleet``) and takes commands for many vehicles in one call, so that an
adapter can batch or broadcast them. Positions are ENU metres in the GCS world frame; an adapter
converts to its vehicles' frame (NED for MAVLink) and nowhere else.

``send_setpoints`` / ``send_setpoint_arrays`` are called every control tick and must not block:
they queue or send without awaiting. The other commands are coroutines that return once the
vehicles accepted the command (or raise ``LinkError`` naming the vehicle and the reason).

Everything the runtime calls on an adapter is declared here; the runtime never asks which class
or URI scheme it holds:

- ``declared_count(uri)``  how many vehicles a URI names (None: discovered), before connecting;
- ``validate_uri(uri, options)`` the URI and adapter options checked, before connecting;
- ``simulated``            the vehicles live inside the adapter (they take ``LinkOptions.starts``);
- ``send_setpoint_arrays`` the hot path; the default builds ``Setpoint`` objects for
  ``send_setpoints``, so an adapter implements one or both;
- ``faults``               the optional fault-injection capability (``FaultInjector``), None when
  the adapter cannot inject faults (real vehicles);
- ``vehicle_limits()``     what its vehicles can fly (``VehicleLimits``; None: unknown).

Adapters are found through the ``gcs.links`` entry-point group (``gcs.links.registry``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.clock import Clock
from gcs.model.faults import Fault
from gcs.model.types import Setpoint, Telemetry, Vec3, VehicleLimits, VehicleStatus

FloatArray = NDArray[np.float64]


class LinkError(RuntimeError):
    """A link-level failure with a sentence a user can act on (names the URI or vehicle)."""


class TelemetrySink(Protocol):
    """Where a link pushes what it hears (the runtime's ``Fleet``)."""

    def on_telemetry(self, sample: Telemetry) -> None:
        """One state sample of one vehicle."""

    def on_telemetry_arrays(
        self,
        uavs: Sequence[str],
        t: float,
        pos: FloatArray,
        vel: FloatArray,
        yaw: FloatArray,
        battery: FloatArray,
        status: NDArray[np.int8],
    ) -> None:
        """Many samples taken at one time ``t`` (a simulator's batch); the same as one
        ``on_telemetry`` per vehicle. ``status`` holds ``status_code`` values."""

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        """A vehicle appeared on the link or is gone from it (``reason`` says why)."""


class SampleSink(ABC):
    """A ``TelemetrySink`` built from ``on_telemetry`` alone: batches are split into samples
    (for tools and tests that look at samples one by one; the runtime's ``Fleet`` takes
    batches as they come)."""

    @abstractmethod
    def on_telemetry(self, sample: Telemetry) -> None: ...

    def on_telemetry_arrays(
        self,
        uavs: Sequence[str],
        t: float,
        pos: FloatArray,
        vel: FloatArray,
        yaw: FloatArray,
        battery: FloatArray,
        status: NDArray[np.int8],
    ) -> None:
        statuses = tuple(VehicleStatus)
        for k, uav in enumerate(uavs):
            p, v = pos[k], vel[k]
            self.on_telemetry(
                Telemetry(
                    uav=uav,
                    t=t,
                    pos=(float(p[0]), float(p[1]), float(p[2])),
                    vel=(float(v[0]), float(v[1]), float(v[2])),
                    yaw=float(yaw[k]),
                    battery=float(battery[k]),
                    status=statuses[int(status[k])],
                )
            )

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None:
        return None


class FaultInjector(Protocol):
    """The optional capability of a link whose vehicles are simulated: apply a fault now."""

    def inject(self, fault: Fault) -> str:
        """Apply ``fault`` (its ``at`` is the caller's business); the UAV id it applied to
        (the new vehicle's for ``add``). ValueError when the fault does not fit the link."""


@dataclass(frozen=True, slots=True)
class LinkOptions:
    """Options common to all links; adapter-specific ones go in ``extra``.

    ``ids`` names the link's vehicles in discovery order (Crazyflie: URI order; MAVLink: system
    id ascending; simulator: start order). Without it an adapter picks its own names.
    ``starts`` gives simulator links their vehicles' initial ENU positions.
    """

    ids: Sequence[str] | None = None
    starts: Sequence[Vec3] | None = None
    telemetry_hz: float = 20.0
    lost_after: float = 1.0  # seconds without telemetry before a vehicle is reported gone
    connect_timeout: float = 10.0
    seed: int = 0
    extra: Mapping[str, Any] = field(default_factory=dict)


class Link(ABC):
    """Base class of all link adapters."""

    schemes: ClassVar[tuple[str, ...]] = ()
    simulated: ClassVar[bool] = False  # vehicles live in the adapter and take options.starts
    # Whether an armed vehicle on the ground follows streamed setpoints (``send_setpoints``):
    # then the runtime takes off into formation, arming and streaming each UAV's leg from its
    # pad to its slot. False (the default): ``takeoff`` climbs vertically first, then the
    # swarm forms in the air (for autopilots that only leave the ground on their take-off
    # command).
    takes_off_by_setpoints: bool = False

    def __init__(self, uri: str, clock: Clock, options: LinkOptions | None = None) -> None:
        self.uri = uri
        self.clock = clock
        self.options = options or LinkOptions()

    @classmethod
    def declared_count(cls, uri: str) -> int | None:
        """How many vehicles ``uri`` names (``sim://?n=3``, a Crazyflie range), None when the
        link discovers them; ValueError for a malformed URI. Reads the URI only."""
        return None

    @classmethod
    def validate_uri(cls, uri: str, options: Mapping[str, Any]) -> None:
        """Check ``uri`` and the adapter options (``LinkOptions.extra``) as the constructor
        would, without connecting or opening anything: ValueError with one sentence naming
        the problem. The default accepts everything."""
        return None

    @property
    def faults(self) -> FaultInjector | None:
        """The fault-injection capability, or None (the default: real vehicles)."""
        return None

    def vehicle_limits(self) -> VehicleLimits | None:
        """What this link's vehicles can fly, or None when the adapter does not know."""
        return None

    @abstractmethod
    async def connect(self, sink: TelemetrySink) -> None:
        """Open the link, discover vehicles, start streaming telemetry into ``sink``."""

    @abstractmethod
    async def close(self) -> None:
        """Stop streaming and release every resource; idempotent."""

    @abstractmethod
    def vehicles(self) -> list[str]:
        """Ids of the vehicles this link currently sees."""

    @abstractmethod
    async def arm(self, ids: Sequence[str]) -> None: ...

    @abstractmethod
    async def takeoff(self, ids: Sequence[str], altitude: float, duration: float) -> None: ...

    @abstractmethod
    async def land(self, ids: Sequence[str], duration: float) -> None: ...

    @abstractmethod
    async def go_to(self, targets: Mapping[str, Vec3], duration: float) -> None: ...

    @abstractmethod
    def send_setpoints(self, setpoints: Sequence[Setpoint]) -> None:
        """Stream one position (+ velocity feed-forward) setpoint per vehicle; never blocks."""

    def send_setpoint_arrays(
        self, ids: Sequence[str], pos: FloatArray, vel: FloatArray, yaw: FloatArray
    ) -> None:
        """``send_setpoints`` with rows of ``pos``/``vel`` (k, 3) and ``yaw`` (k,) for ``ids``;
        what the control loop calls every tick. The default builds one ``Setpoint`` per row."""
        self.send_setpoints(
            [
                Setpoint(u, (p[0], p[1], p[2]), (v[0], v[1], v[2]), y)
                for u, p, v, y in zip(ids, pos.tolist(), vel.tolist(), yaw.tolist(), strict=True)
            ]
        )

    @abstractmethod
    async def stop(self, ids: Sequence[str]) -> None:
        """Hold position (hover) where they are."""

    @abstractmethod
    async def emergency_stop(self, ids: Sequence[str]) -> None:
        """Cut motors now."""

    async def disarm(self, ids: Sequence[str]) -> None:
        """Disarm vehicles standing on the ground (after an arm that the flight does not use).
        Default, for a link without its own: ``land`` them, after which an autopilot on the
        ground disarms by itself."""
        await self.land(ids, 1.0)

    async def __aenter__(self) -> Link:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
