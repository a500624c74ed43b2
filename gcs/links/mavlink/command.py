"""COMMAND_LONG round trips: send, await the matching COMMAND_ACK, retry, explain failures.

An ACK matches on (vehicle system id, command), as MAVSDK and QGroundControl match them; one
command of a kind is outstanding per vehicle at a time (a second caller waits its turn), so an ACK
is never credited to the wrong request. IN_PROGRESS extends the wait, TEMPORARILY_REJECTED is
retried after a short pause, the other results end the call with a ``LinkError`` naming the
vehicle, the command and the result.

Timeouts are wall-clock (they measure the network and the autopilot, not mission time).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass

from gcs.links.base import LinkError
from gcs.links.mavlink.codec import enum_name, mavlink

log = logging.getLogger(__name__)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS


class CommandError(LinkError):
    """A command that a vehicle refused or never acknowledged."""

    def __init__(self, message: str, uav: str, command: int, result: int | None) -> None:
        super().__init__(message)
        self.uav = uav
        self.command = command
        self.result = result  # None: no acknowledgement


class _Lost(Exception):
    """Internal: the vehicle was declared lost while a command waited for its ACK."""


def command_name(command: int) -> str:
    name = enum_name("MAV_CMD", command)
    return name.removeprefix("MAV_CMD_")


# 8 attempts of 0.5 s: the same 4 s as 4 of 1 s, but a link losing 20 % each way (an exchange
# lost 36 % of the time) fails one exchange in ~3500 instead of one in ~60
ACK_TIMEOUT = 0.5  # s per attempt
RETRIES = 7  # attempts after the first


@dataclass(frozen=True, slots=True)
class RetryPolicy:
    timeout: float = ACK_TIMEOUT
    retries: int = RETRIES
    reject_pause: float = 0.25  # s before retrying a TEMPORARILY_REJECTED command


class CommandTracker:
    """Pending commands of one link, keyed by (system id, command)."""

    def __init__(self, policy: RetryPolicy | None = None) -> None:
        self.policy = policy or RetryPolicy()
        self._waiting: dict[tuple[int, int], asyncio.Future[int]] = {}
        self._locks: dict[tuple[int, int], asyncio.Lock] = {}
        self.unmatched_acks = 0
        self.accepted: dict[int, int] = {}  # commands acknowledged ACCEPTED, by command
        self.unacknowledged: dict[int, int] = {}  # commands that got no ACK at all

    def fail(self, sysid: int, reason: str) -> None:
        """End every command waiting on ``sysid`` now (the vehicle was lost)."""
        for (sid, _), fut in list(self._waiting.items()):
            if sid == sysid and not fut.done():
                fut.set_exception(_Lost(reason))

    def on_ack(self, sysid: int, command: int, result: int) -> None:
        fut = self._waiting.get((sysid, command))
        if fut is None or fut.done():
            self.unmatched_acks += 1
            return
        fut.set_result(result)

    async def run(
        self,
        uav: str,
        sysid: int,
        command: int,
        send: Callable[[int], None],
        policy: RetryPolicy | None = None,
    ) -> None:
        """Send with ``send(confirmation)`` until ACCEPTED; raise CommandError otherwise."""
        pol = policy or self.policy
        key = (sysid, command)
        lock = self._locks.setdefault(key, asyncio.Lock())
        name = command_name(command)
        loop = asyncio.get_running_loop()
        async with lock:
            attempts = 0
            last: int | None = None
            while attempts <= pol.retries:
                fut: asyncio.Future[int] = loop.create_future()
                self._waiting[key] = fut
                send(min(attempts, 255))
                attempts += 1
                try:
                    result = await asyncio.wait_for(asyncio.shield(fut), pol.timeout)
                    while result == IN_PROGRESS:
                        fut = loop.create_future()
                        self._waiting[key] = fut
                        result = await asyncio.wait_for(asyncio.shield(fut), pol.timeout * 5)
                except TimeoutError:
                    continue
                except _Lost as lost:
                    raise CommandError(
                        f"{uav} (system {sysid}) was lost during {name}: {lost}", uav, command, None
                    ) from None
                finally:
                    self._waiting.pop(key, None)
                last = result
                if result == ACCEPTED:
                    self.accepted[command] = self.accepted.get(command, 0) + 1
                    return
                if result == TEMPORARILY_REJECTED and attempts <= pol.retries:
                    await asyncio.sleep(pol.reject_pause)
                    continue
                break
            if last is None:
                self.unacknowledged[command] = self.unacknowledged.get(command, 0) + 1
                total = attempts * pol.timeout
                raise CommandError(
                    f"{uav} (system {sysid}) did not acknowledge {name} "
                    f"({attempts} attempts over {total:.1f} s)",
                    uav,
                    command,
                    None,
                )
            verdict = {
                DENIED: "denied",
                UNSUPPORTED: "does not support",
                TEMPORARILY_REJECTED: "temporarily rejected",
            }.get(last, "failed")
            raise CommandError(
                f"{uav} (system {sysid}) {verdict} {name} ({enum_name('MAV_RESULT', last)})",
                uav,
                command,
                last,
            )


__all__ = ["CommandError", "CommandTracker", "RetryPolicy", "command_name"]
