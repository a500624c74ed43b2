"""The one adapter protocol every fleet implements (simulator, Crazyflie, MAVLink).

A link owns the I/O to a set of vehicles. It pushes telemetry and presence changes into a
``TelemetrySink`` (the ``Fleet``) and takes commands for many vehicles in one call, so that an
adapter can batch or broadcast them. Positions are ENU metres in the GCS world frame; an adapter
converts to its vehicles' frame (NED for MAVLink) and nowhere else.

``send_setpoints`` is called every control tick and must not block: it queues or sends without
awaiting. The other commands are coroutines that return once the vehicles accepted the command
(or raise ``LinkError`` naming the vehicle and the reason).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

from gcs.clock import Clock
from gcs.types import Setpoint, Telemetry, Vec3


class LinkError(RuntimeError):
    """A link-level failure with a sentence a user can act on (names the URI or vehicle)."""


class TelemetrySink(Protocol):
    def on_telemetry(self, sample: Telemetry) -> None: ...

    def on_presence(self, uav: str, present: bool, reason: str = "") -> None: ...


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

    def __init__(self, uri: str, clock: Clock, options: LinkOptions | None = None) -> None:
        self.uri = uri
        self.clock = clock
        self.options = options or LinkOptions()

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

    @abstractmethod
    async def stop(self, ids: Sequence[str]) -> None:
        """Hold position (hover) where they are."""

    @abstractmethod
    async def emergency_stop(self, ids: Sequence[str]) -> None:
        """Cut motors now."""

    async def __aenter__(self) -> Link:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
