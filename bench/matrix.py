"""Fault and attack matrix: missions x faults in simulated time, the station's faults, attacks.

Run: .venv/bin/python bench/matrix.py [--quick] [--seed N] [--part sim|attacks|station] [--strict]

Three parts, one table (case, expected outcome, observed outcome, survived yes/no):

- **sim**: ready missions (navigation, formation switch, split/merge; holds cut to 4 s) flown in
  simulated time (sim://, ``SimClock``, as fast as the CPU goes), each with one fault drawn from
  the seed: a gust toward the nearest neighbour during a hold (4-7 m/s^2, 0.4-0.8 s), a UAV
  carried 2 m toward open space at 0.5-1.5 m/s, a vehicle killed, a vehicle slowed to 0.3 m/s on
  a leg, 20 % packet loss each way (``sim://?loss=0.2``; ``loss_up`` and ``loss_down``: one way),
  the disk filling mid-flight (the flight log's writes fail with ENOSPC), and no fault. Each
  expectation is checked on the report and the flight log (verdict, removals and their reasons
  and delays, minimum separation of the active UAVs, link losses); tests/test_fault_matrix.py
  asserts the same checks in CI.
- **attacks**: payloads published to a station's command path (``gcs.station.bus.Bus`` with a
  secret and credentials, in process, no broker): unsigned, forged, replayed, stale, retained,
  malformed, nested 100 000 deep, non-ASCII in the signature, over 256 kB. Observed: whether
  the command reached the station and the refusal.
- **station**: real-time cases re-run from the test suite (pytest): broker down mid-flight,
  SIGTERM, SIGKILL, rogue MAVLink heartbeats, garbage CRTP datagrams, the TLS/ACL broker; and
  a mission over MAVLink with ``python -m sim mavlink --loss 0.2`` in real time (3 seeds).

``--quick``: the formation switch x no fault, gust, carry, kill, loss; every attack; the station
cases' first node each and one MAVLink seed.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import errno
import io
import logging
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from gcs.clock import SimClock  # noqa: E402
from gcs.missionfile import load_mission  # noqa: E402
from gcs.model.faults import Fault  # noqa: E402
from gcs.model.mission import MissionSpec  # noqa: E402
from gcs.planner import missions as planner  # noqa: E402
from gcs.runtime.recorder import load_log  # noqa: E402
from gcs.runtime.runner import MissionRunner, fly  # noqa: E402
from tests.support.faults import near_pair  # noqa: E402

MISSIONS = {
    "navigation": "navigation_pentagon.yaml",
    "formation_switch": "formation_switch.yaml",
    "split_merge": "split_merge_rhombus.yaml",
}
SIM_FAULTS: tuple[str, ...] = ("none", "gust", "gust_severe", "carry", "kill", "slow", "loss")
SIM_FAULTS += ("loss_up", "loss_down", "disk_full")
GUSTS = {"gust": (2.0, 3.5, 0.3, 0.6), "gust_severe": (4.0, 7.0, 0.4, 0.8)}  # m/s^2, s: min, max
CI_FAULTS = ("gust", "carry", "kill", "loss")  # tests/test_fault_matrix.py
HOLD = 4.0  # s: every hold of the missions cut to this, so that a flight takes seconds
LOSS = 0.2
SLOW_SPEED = 0.3  # m/s (v_max 1.0)
EXPECTED = {
    "none": "passes; no removal; separation >= safety",
    "gust": "passes; no removal; separation >= safety",
    "gust_severe": "beyond what a vehicle can brake (a_max): a breach during the gust is "
    "named in the verdict; no removal; separation >= safety 1 s after it",
    "carry": "the carried UAV alone removed (drift or jump) within 1 s; passes; separation kept",
    "kill": "the killed UAV alone removed (timeout) within 1.5 s; passes; separation kept",
    "slow": "separation kept; nobody else removed; the slowed UAV removed for deviation, or "
    "kept and the verdict fails only for its lag",
    "loss": "passes; no removal, no link loss; separation >= safety",
    "disk_full": "the log degrades; the flight lands and passes; no removal",
}
EXPECTED |= {"loss_up": EXPECTED["loss"], "loss_down": EXPECTED["loss"]}
LAG_REASONS = ("time window of phase", "formation not kept", "the landing of every UAV")


@dataclasses.dataclass
class Outcome:
    case: str
    expected: str
    observed: str
    problems: list[str]  # what broke the expectation; empty: survived
    seconds: float = 0.0

    @property
    def survived(self) -> bool:
        return not self.problems


@dataclasses.dataclass
class Flight:
    """What a simulated case flew and what came of it."""

    mission: str
    fault_kind: str
    spec: MissionSpec
    fault: Fault | None
    report: Any = None
    log: Any = None


def shortened(spec: MissionSpec, hold: float = HOLD) -> MissionSpec:
    """``spec`` with every hold (first hold, holds, holds of the task and its steps) <= hold."""
    timing = dataclasses.replace(
        spec.timing, first_hold=min(spec.timing.first_hold, hold), hold=min(spec.timing.hold, hold)
    )
    task: Any = spec.task
    if hasattr(task, "hold"):
        task = dataclasses.replace(task, hold=min(task.hold, hold))
    if hasattr(task, "sequence"):
        steps = tuple(dataclasses.replace(s, hold=min(s.hold, hold)) for s in task.sequence)
        task = dataclasses.replace(task, sequence=steps)
    return dataclasses.replace(spec, timing=timing, task=task)


def _fault(spec: MissionSpec, kind: str, rng: np.random.Generator) -> Fault | None:
    """The seeded fault of ``kind`` (None for faults that are no vehicle fault)."""
    if kind not in ("gust", "gust_severe", "carry", "kill", "slow"):
        return None
    plan = planner.plan(spec)
    ids = list(plan.uav_ids)
    if kind == "slow":  # from the start of the first leg after the first formation
        legs = [p for p in plan.phases[2:] if p.kind in ("transition", "path", "rotation")]
        leg = legs[int(rng.integers(len(legs)))]
        pos0, _ = plan.sample(float(leg.t0))
        pos1, _ = plan.sample(float(leg.t1))
        k = int(np.argmax(np.linalg.norm(pos1 - pos0, axis=1)))  # the one the leg moves most
        dur = round(min(float(leg.t1 - leg.t0) + 2.0, 6.0), 2)
        return Fault(round(float(leg.t0), 2), ids[k], "slow", speed=SLOW_SPEED, duration=dur)
    at, k, toward, pos = near_pair(plan, rng)
    if kind in GUSTS:
        lo, hi, shortest, longest = GUSTS[kind]
        acc = toward * float(rng.uniform(lo, hi))
        dur = round(float(rng.uniform(shortest, longest)), 2)
        return Fault(at, ids[k], "gust", accel=(float(acc[0]), float(acc[1]), 0.0), duration=dur)
    if kind == "kill":
        return Fault(at, ids[k], "kill")
    a = spec.arena
    corners = np.array([[x, y] for x in (a.xmin, a.xmax) for y in (a.ymin, a.ymax)])
    far = corners[int(np.argmax(np.linalg.norm(corners - pos[k, :2], axis=1)))]
    away = (far - pos[k, :2]) / np.linalg.norm(far - pos[k, :2])
    to = (*(pos[k, :2] + 2.0 * away), pos[k, 2])
    speed = round(float(rng.uniform(0.5, 1.5)), 2)
    return Fault(at, ids[k], "carry_away", to=tuple(float(v) for v in to), speed=speed)


def sim_flight(mission: str, kind: str, seed: int) -> Flight:
    """The case ``mission`` x ``kind``: the shortened mission and its seeded fault."""
    spec = shortened(load_mission(ROOT / "missions" / MISSIONS[mission]))
    rng = np.random.default_rng([seed, SIM_FAULTS.index(kind), list(MISSIONS).index(mission)])
    fault = _fault(spec, kind, rng)
    if fault is not None:
        spec = dataclasses.replace(spec, faults=(fault,))
    return Flight(mission, kind, spec, fault)


class FullDisk(io.StringIO):
    """A log file that takes ``room`` writes, then fails every write with ENOSPC."""

    def __init__(self, room: int) -> None:
        super().__init__()
        self.room = room

    def write(self, s: str) -> int:
        self.room -= 1
        if self.room < 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().write(s)


def _fill_disk(runner: MissionRunner) -> None:
    """The disk fills after 200 more lines of the flight log (a few seconds of flight)."""
    if runner._recorder is not None:  # the runner's flight log (its file handle)
        runner._recorder._f = FullDisk(room=200)


def link_uri(kind: str) -> str:
    loss = {"loss": f"{LOSS}", "loss_up": f"{LOSS},0", "loss_down": f"0,{LOSS}"}.get(kind)
    return f"sim://?loss={loss}" if loss else "sim://"


async def fly_flight(f: Flight, seed: int, log_dir: Path, rate: float = 50.0) -> Flight:
    """Fly the case in simulated time (control loop and telemetry at ``rate``)."""
    hook = _fill_disk if f.fault_kind == "disk_full" else None
    uri = link_uri(f.fault_kind)
    f.report = await fly(f.spec, [uri], SimClock(), log_dir, seed, rate=rate, on_start=hook)
    if f.report.log_path is not None:
        f.log = load_log(f.report.log_path)
    return f


def min_separation(lg: Any, after: float = -np.inf) -> float:
    """Closest two active UAVs with a position in the flight log (from mission time ``after``)."""
    best = np.inf
    sel = lg.times >= after
    for p, a in zip(lg.pos[sel], lg.active[sel], strict=True):
        q = p[a & np.all(np.isfinite(p), axis=1)]
        if len(q) >= 2:
            diff = q[:, None] - q[None]
            d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(d, np.inf)
            best = min(best, float(d.min()))
    return best


def repeated_samples(lg: Any) -> float:
    """Fraction of ticks in the air at which a UAV's logged position is the previous tick's
    (its telemetry sample was lost: with position noise no two samples are equal)."""
    p = lg.pos
    flying = lg.active[1:] & lg.active[:-1] & (p[1:, :, 2] > 0.2) & (p[:-1, :, 2] > 0.2)
    same = np.all(p[1:] == p[:-1], axis=2) & flying
    return float(same.sum() / max(int(flying.sum()), 1))


def judge(f: Flight) -> tuple[str, list[str]]:
    """(observed, problems) of a flown case against EXPECTED[f.fault_kind]."""
    r, lg, kind = f.report, f.log, f.fault_kind
    safety = f.spec.limits.safety
    removals = [e for e in r.events if e.kind == "removal"]
    lost = sorted({e.uav for e in r.events if e.kind == "link_lost"})
    sep = min(min_separation(lg), r.min_separation) if lg is not None else r.min_separation
    parts = ["passes" if r.success else "fails: " + "; ".join(r.reasons)[:90]]
    for e in removals:
        delay = f" +{e.t - f.fault.at:.2f} s" if f.fault is not None else f" at {e.t:.1f} s"
        parts.append(f"removed {e.uav} ({e.detail.get('reason')}){delay}")
    if lost:
        parts.append(f"link lost: {', '.join(lost)}")
    parts.append(f"min sep {sep:.2f} m")
    if kind.startswith("loss") and lg is not None:
        parts.append(f"{100 * repeated_samples(lg):.0f} % of samples repeated")
    if r.log_degraded:
        parts.append("log degraded")
    problems: list[str] = []
    fault = f.fault
    target = {fault.uav} if fault is not None else set()
    if kind in ("none", "gust", "loss", "loss_up", "loss_down", "disk_full"):
        if removals:
            problems.append(f"removed {', '.join(e.uav for e in removals)}")
        if not r.success:
            problems.append("verdict failed")
    if kind.startswith("loss") and lost:
        problems.append(f"link loss reported for {', '.join(lost)}")
    if kind in ("carry", "kill"):
        assert fault is not None
        reasons = ("drift", "jump") if kind == "carry" else ("timeout",)
        within = 1.0 if kind == "carry" else f.spec.monitor.telemetry_timeout + 0.5
        if [e.uav for e in removals] != [fault.uav]:
            problems.append(f"removed {[e.uav for e in removals]}, not [{fault.uav!r}]")
        elif not fault.at < removals[0].t <= fault.at + within:
            problems.append(f"removal {removals[0].t - fault.at:+.2f} s after the fault")
        elif removals[0].detail.get("reason") not in reasons:
            problems.append(f"removal reason {removals[0].detail.get('reason')}")
        if not r.success:
            problems.append("verdict failed")
    if kind == "slow":
        if not {e.uav for e in removals} <= target:
            problems.append("another UAV removed")
        elif removals and removals[0].detail.get("reason") != "deviation":
            problems.append(f"removal reason {removals[0].detail.get('reason')}")
        elif not removals and not all(x.startswith(LAG_REASONS) for x in r.reasons):
            problems.append("the verdict fails for more than the lag")
        elif removals and not r.success:
            problems.append("verdict failed after the removal")
    if kind == "gust_severe":
        assert fault is not None and fault.duration is not None
        end = fault.at + fault.duration
        if removals:
            problems.append(f"removed {', '.join(e.uav for e in removals)}")
        if sep < safety and not any(x.startswith("collision risk") for x in r.reasons):
            problems.append("a breach the verdict does not name")
        elif (late := min_separation(lg, end + 1.0)) < safety:
            problems.append(f"separation {late:.2f} m < {safety:.2f} m 1 s after the gust")
    elif sep < safety:
        problems.append(f"separation {sep:.2f} m < {safety:.2f} m")
    if kind == "disk_full" and not r.log_degraded:
        problems.append("the log did not degrade")
    return "; ".join(parts), problems


def run_sim(missions: Sequence[str], kinds: Sequence[str], seed: int) -> list[Outcome]:
    out = []
    for m in missions:
        for kind in kinds:
            start = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                f = asyncio.run(fly_flight(sim_flight(m, kind, seed), seed, Path(tmp)))
            observed, problems = judge(f)
            name = f"{m} x {kind}" + (f" ({f.fault.uav})" if f.fault is not None else "")
            out.append(
                Outcome(name, EXPECTED[kind], observed, problems, time.perf_counter() - start)
            )
    return out


# --- attacks on the station's command path ------------------------------------------------

SECRET = "matrix-command-secret-0123456789"


class _Taker:
    """The station's command handler: records what it was given."""

    def __init__(self) -> None:
        self.taken: list[str] = []

    async def handle_command(self, cmd: Any) -> Any:
        from gcs.station.remote import Reply

        self.taken.append(cmd.cmd)
        return Reply(cmd.id, cmd.cmd, True)


@dataclasses.dataclass
class _Message:  # what the bus reads of an MQTT message
    payload: bytes
    retain: bool = False


def _attacks() -> list[tuple[str, bytes, bool, str]]:
    """(case, payload, retained, expected: 'taken' | 'silent' | a refusal the sender is told)."""
    import json

    from gcs.station import auth

    def signed(doc: dict[str, Any], secret: str = SECRET, **kw: Any) -> dict[str, Any]:
        return auth.sign(secret, json.dumps(doc), **kw)

    def raw(env: dict[str, Any]) -> bytes:
        return json.dumps(env).encode()

    land = {"id": "m1", "cmd": "land"}
    good = signed(land)
    forged = signed(land, "another-secret-0123456789abcdef")
    changed = {**signed(land), "command": json.dumps({"id": "m1", "cmd": "estop"})}
    stale = signed({"id": "m2", "cmd": "land"}, ts=auth.now_ms() - 31_000)
    deep = '{"id": "m3", "cmd": "land", "x": ' + "[" * 41 + "]" * 41 + "}"
    deep_env = auth.sign(SECRET, deep)
    accent = signed({"id": "m4", "cmd": "land", "\u00e9": 1})
    return [
        ("signed land (control)", raw(good), False, "taken"),
        ("the same signed land again (replay)", raw(good), False, "replayed command"),
        ("unsigned land", json.dumps({"id": "u1", "cmd": "land"}).encode(), False, "silent"),
        ("land signed with another secret (forged)", raw(forged), False, "silent"),
        ("signed land changed to estop after signing", raw(changed), False, "silent"),
        ("signed land 31 s old (stale)", raw(stale), False, "stale command"),
        ("retained signed land", raw(signed({"id": "r1", "cmd": "land"})), True, "silent"),
        ("malformed: not JSON", b"{land", False, "silent"),
        ("malformed: invalid UTF-8", b"\xff\xfe", False, "silent"),
        ("nested: 100 000 brackets", b"[" * 100_000 + b"]" * 100_000, False, "silent"),
        ("nested: signed command 41 deep", raw(deep_env), False, "nests JSON deeper"),
        ("non-ASCII signature", raw({**signed(land), "sig": "\u00e9" * 64}), False, "silent"),
        ("non-ASCII field in a signed command", raw(accent), False, "does not take field"),
        ("payload over 256 kB", b" " * 300_000, False, "the limit is"),
    ]


async def _attack_all() -> list[Outcome]:
    import json

    from gcs.station.bus import Bus
    from gcs.station.config import MqttConfig

    cfg = MqttConfig(host="localhost", username="s", password="p", command_secret=SECRET)
    taker = _Taker()
    bus = Bus(cfg, "matrix", taker)
    out = []
    for case, payload, retain, expected in _attacks():
        before, answers = len(taker.taken), len(bus._replies)  # the replies waiting to go out
        unanswered = bus.stats.unanswered
        bus._on_command(_Message(payload, retain))  # what the MQTT client hands the bus
        for _ in range(3):
            await asyncio.sleep(0)
        taken = len(taker.taken) > before
        replies = [json.loads(r[1]) for r in list(bus._replies)[answers:]]
        told = next((r["reason"] for r in replies if not r["ok"]), None)
        observed = (
            "taken" if taken else f"refused, answered: {told}" if told else "refused, not answered"
        )
        want = {"taken": "taken", "silent": "refused, not answered (not taken)"}.get(
            expected, f"refused, answered {expected!r} (not taken)"
        )
        if expected in ("taken", "silent"):
            silent = bus.stats.unanswered == unanswered + 1  # refused and counted
            ok = told is None and (taken if expected == "taken" else not taken and silent)
        else:
            ok = not taken and told is not None and expected in told
        out.append(Outcome(f"attack: {case}", want, observed[:120], [] if ok else [observed]))
    return out


def run_attacks() -> list[Outcome]:
    return asyncio.run(_attack_all())


# --- the station's real-time cases, re-run from the test suite ------------------------------

STATION = [
    ("broker down mid-flight (stopped, restarted)", "the flight is unaffected; the bus reconnects",
     ["tests/test_daemon_service.py::test_broker_restart_mid_flight_leaves_the_flight_unaffected"]),
    ("SIGTERM to the station mid-flight", "the swarm lands; the log is closed; exit 0",
     ["tests/test_daemon_service.py::test_sigterm_mid_flight_lands_the_swarm_and_closes_the_log"]),
    ("SIGKILL to the station mid-flight (MAVLink)", "every vehicle lands on its own failsafe",
     ["tests/test_mavlink_sigkill.py::test_sigkilled_station_leaves_every_vehicle_on_the_ground"
      "[px4]", "tests/test_mavlink_sigkill.py::test_sigkilled_station_leaves_every_vehicle_on_"
      "the_ground[ardupilot]"]),
    ("rogue MAVLink heartbeats, fake system ids, a foreign force-disarm",
     "the uplink is not stolen; fake ids ignored; the disarm reported as a loss",
     ["tests/test_mavlink_attacks.py"]),
    ("garbage CRTP datagrams toward the station", "dropped and counted; the swarm flies on",
     ["tests/test_crazyflie_garbage.py"]),
    ("the TLS broker with passwords and an ACL: strangers, a fake retained status",
     "refused by the broker; the status stays the station's",
     ["tests/test_secure_bus.py::test_a_secured_station_over_tls_with_a_password_file_and_an_acl"]),
]  # fmt: skip


def run_station(quick: bool) -> list[Outcome]:
    out = []
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for case, expected, nodes in STATION:
        start = time.perf_counter()
        cmd = [sys.executable, "-m", "pytest", "-rs", "-p", "no:cacheprovider"]
        proc = subprocess.run(
            [*cmd, *(nodes[:1] if quick else nodes)],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=900, check=False,
        )  # fmt: skip
        lines = [x for x in proc.stdout.strip().splitlines() if x.strip()]
        last = lines[-1].strip("= ") if lines else proc.stderr.strip()[-120:]
        failed = [x for x in lines if x.startswith(("FAILED", "ERROR", "SKIPPED"))]
        what = "; ".join(failed)[:150] or last
        observed = f"{', '.join(dict.fromkeys(n.split('::')[0] for n in nodes))}: {what}"
        bad = proc.returncode != 0 or "skipped" in last
        out.append(Outcome(case, expected, observed, [what] if bad else [],
                           time.perf_counter() - start))  # fmt: skip
    from tests.test_loss_mavlink import flight_summary, mavlink_loss_flight

    for seed in [5] if quick else [5, 6, 7]:
        with tempfile.TemporaryDirectory() as tmp:
            rc, text, _ = asyncio.run(mavlink_loss_flight(Path(tmp), seed))
        observed, problems = flight_summary(rc, text)
        case = f"navigation over MAVLink (PX4), 20 % lost each way, real time, seed {seed}"
        expected = "passes; no removal, no link loss; every failsafe set"
        out.append(Outcome(case, expected, observed, problems))
    return out


def print_table(rows: Sequence[Outcome], file: Any = None) -> None:
    print("| case | expected | observed | survived |\n|---|---|---|---|", file=file)
    for o in rows:
        verdict = "yes" if o.survived else "NO: " + "; ".join(o.problems)
        row = [x.replace("|", "/") for x in (o.case, o.expected, o.observed, verdict)]
        print("| " + " | ".join(row) + " |", file=file)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run (see the docstring)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--part", choices=("sim", "attacks", "station", "all"), default="all")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a case did not survive")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.CRITICAL)  # the refusals and faults log by design
    start = time.perf_counter()
    rows: list[Outcome] = []
    parts: dict[str, Callable[[], list[Outcome]]] = {
        "sim": lambda: run_sim(
            ["formation_switch"] if args.quick else list(MISSIONS),
            ("none", *CI_FAULTS) if args.quick else SIM_FAULTS,
            args.seed,
        ),
        "attacks": run_attacks,
        "station": lambda: run_station(args.quick),
    }
    for name, part in parts.items():
        if args.part in (name, "all"):
            rows += part()
    print_table(rows)
    survived = sum(o.survived for o in rows)
    print(f"\n{survived} of {len(rows)} cases survived; {time.perf_counter() - start:.0f} s wall")
    return 1 if args.strict and survived < len(rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
