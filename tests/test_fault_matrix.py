"""The fault matrix's simulated-time part (bench/matrix.py) in CI: ready missions (navigation,
formation switch, split/merge; holds cut to 4 s) x a gust toward the nearest neighbour, a UAV
carried away, a vehicle killed and 20 % packet loss each way (sim://?loss=0.2), each flown in
simulated time at 20 Hz and held to its expected outcome (bench/matrix.py EXPECTED)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from bench.matrix import (
    CI_FAULTS,
    EXPECTED,
    MISSIONS,
    Flight,
    fly_flight,
    judge,
    min_separation,
    repeated_samples,
    sim_flight,
)

SEED = 1
RATE = 20.0  # control loop and telemetry (the bench flies at 50 Hz); 20 Hz keeps CI short


@pytest.mark.parametrize("kind", CI_FAULTS)
@pytest.mark.parametrize("mission", list(MISSIONS))
async def test_each_case_has_its_expected_outcome(mission: str, kind: str, tmp_path: Path) -> None:
    f = await fly_flight(sim_flight(mission, kind, SEED), SEED, tmp_path, rate=RATE)
    observed, problems = judge(f)
    assert problems == [], f"{mission} x {kind}: expected {EXPECTED[kind]}; observed {observed}"
    r, safety = f.report, f.spec.limits.safety
    assert r.success, r.reasons
    assert r.flown_time is not None  # every UAV confirmed on the ground
    assert min_separation(f.log) >= safety and r.min_separation >= safety
    removals = [e for e in r.events if e.kind == "removal"]
    assert not any(e.kind == "link_lost" for e in r.events)
    if kind in ("carry", "kill"):
        assert f.fault is not None
        assert [e.uav for e in removals] == [f.fault.uav]
        delay = removals[0].t - f.fault.at
        assert 0.0 < delay <= (1.0 if kind == "carry" else 1.5), delay
        reasons = ("drift", "jump") if kind == "carry" else ("timeout",)
        assert removals[0].detail["reason"] in reasons
    else:
        assert removals == []  # no false removal: not under a gust, nor under 20 % loss
    if kind == "loss":  # the loss was real: about a fifth of the samples never came
        assert 0.15 <= repeated_samples(f.log) <= 0.25


async def test_the_checks_fail_a_flight_that_misses_its_expectation(tmp_path: Path) -> None:
    """A killed vehicle's flight judged as a gust or a loss case (no removal expected), and a
    loss-free flight judged as a carry, are failures naming what was wrong."""
    f = await fly_flight(sim_flight("split_merge", "kill", SEED), SEED, tmp_path, rate=RATE)
    assert f.fault is not None and judge(f)[1] == []
    for kind in ("gust", "loss"):
        _, problems = judge(dataclasses.replace(f, fault_kind=kind))
        assert f"removed {f.fault.uav}" in problems
    as_carry = Flight(f.mission, "carry", f.spec, f.fault, f.report, f.log)
    _, problems = judge(as_carry)
    assert len(problems) == 1 and problems[0].startswith("removal +1.0")  # a carry: within 1 s
    assert repeated_samples(f.log) < 0.02  # no loss: no sample is repeated
