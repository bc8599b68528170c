"""Reference exchanges of `cosim bench lockstep` as processes: rates, payloads, no strays."""

from __future__ import annotations

import importlib.util

import pytest

from benchmarks import baselines
from tests.helpers import PATIENCE, pid_alive

STEPS = 300
PAYLOAD = bytes((i * 37 + 11) % 256 for i in range(200))  # 200 bytes, not all alike

needs_helics = pytest.mark.skipif(
    importlib.util.find_spec("helics") is None,
    reason="helics is not installed (the optional 'bench' extra: pip install -e '.[bench]')",
)


def _check_run(measure, **kwargs) -> None:
    seen: list[list[int]] = []
    rate = measure(STEPS, PAYLOAD, on_pids=seen.append, **kwargs)
    # No lower bound on the rate: a loaded machine may stall the whole exchange for seconds.
    # _run_group already refuses a non-positive or non-finite rate; the figure itself is the
    # benchmark's business (cosim bench lockstep), not a test's.
    assert rate > 0, f"{rate!r} steps/s"
    assert len(seen) == 1 and seen[0], "the run reported no child pids"
    leftovers = [pid for pid in seen[0] if pid_alive(pid)]
    assert not leftovers, f"child processes left behind: {leftovers}"


@pytest.mark.parametrize("receive", ["fifo", "queue"])
def test_zenoh_roundtrip(receive: str) -> None:
    # The role processes compare every echoed payload with PAYLOAD and fail loudly otherwise.
    _check_run(baselines.zenoh_roundtrip, receive=receive)


def test_zenoh_roundtrip_over_mutual_tls(tmp_path) -> None:
    from benchmarks.lockstep import make_test_certificates

    assert make_test_certificates(tmp_path / "tls", ["plant", "controller"]) is None
    _check_run(baselines.zenoh_roundtrip, tls=tmp_path / "tls")


def test_zenoh_roundtrip_uses_two_processes() -> None:
    seen: list[list[int]] = []
    baselines.zenoh_roundtrip(20, b"", on_pids=seen.append)
    assert len(seen[0]) == 2
    assert not [pid for pid in seen[0] if pid_alive(pid)]


@needs_helics
def test_helics_exchange() -> None:
    # The federates compare every received and echoed payload with PAYLOAD, step by step.
    _check_run(baselines.helics_exchange)


@needs_helics
def test_helics_exchange_uses_three_processes() -> None:
    seen: list[list[int]] = []
    baselines.helics_exchange(20, PAYLOAD, on_pids=seen.append)
    assert len(seen[0]) == 3
    assert not [pid for pid in seen[0] if pid_alive(pid)]


def test_failing_child_raises_with_its_stderr() -> None:
    group = baselines._Group(deadline_s=PATIENCE)
    try:
        group.start("no-such-role", [], PAYLOAD)
        with pytest.raises(RuntimeError, match="usage: python -m benchmarks.baselines"):
            group.expect("no-such-role", "READY")
    finally:
        pids = group.pids
        group.stop_all()
    assert not [pid for pid in pids if pid_alive(pid)]
