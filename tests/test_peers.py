"""The peers' comparison script's summary (``benchmarks/peers.py``): the medians and
the within-round ratios it reports. The peers themselves are not installed here."""

import importlib.util
import pathlib

import pytest

_PATH = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "peers.py"
_SPEC = importlib.util.spec_from_file_location("peers", _PATH)
peers = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(peers)

OURS = "granusph (SPH, this project)"


def row(code, case, particles, rate):
    return dict(code=code, case=case, particles=particles, particle_steps_per_s=rate)


def test_ratios_are_taken_within_a_round_and_their_median_reported():
    # Round 3 is a slow spell for granusph only. The rounds' ratios read 1.5, 2.0 and
    # 0.6, median 1.5; the ratio of the medians (3e6 / 2.5e6) would read 1.2.
    rounds = [
        [row(OURS, "a", 2304, 3e6), row("MPM", "a", 2401, 2e6)],
        [row(OURS, "a", 2304, 6e6), row("MPM", "a", 2401, 3e6)],
        [row(OURS, "a", 2304, 1.5e6), row("MPM", "a", 2401, 2.5e6)],
    ]
    table = {r["code"]: r for r in peers.summarise(rounds)}
    assert table[OURS]["particle_steps_per_s"] == 3e6
    assert table["MPM"]["particle_steps_per_s"] == 2.5e6
    assert table["MPM"]["ratio"] == pytest.approx(1.5)
    assert table["MPM"]["ratio_low"] == pytest.approx(0.6)
    assert table["MPM"]["ratio_high"] == pytest.approx(2.0)
    assert "ratio" not in table[OURS]
    assert (table["MPM"]["rounds"], table["MPM"]["failed"]) == (3, 0)


def test_a_round_that_failed_is_counted_and_its_error_kept():
    rounds = [
        [row(OURS, "a", 2304, 3e6), row("MPM", "a", 2401, 2e6)],
        [row(OURS, "a", 2304, 3e6), dict(code="MPM", case="a", error="timed out")],
        [dict(code=OURS, case="a", error="raise --steps"), row("MPM", "a", 2401, 1e6)],
    ]
    table = {r["code"]: r for r in peers.summarise(rounds)}
    assert (table["MPM"]["rounds"], table["MPM"]["failed"]) == (2, 1)
    assert table["MPM"]["errors"] == ["timed out"]
    assert (table[OURS]["rounds"], table[OURS]["failed"]) == (2, 1)
    # Only round 1 has both codes: its ratio alone.
    assert table["MPM"]["ratio"] == pytest.approx(1.5)
    assert table["MPM"]["particle_steps_per_s"] == pytest.approx(1.5e6)


def test_a_peer_without_its_case_is_compared_with_the_nearest_size_and_errors_kept():
    rounds = [
        [row(OURS, "small", 2304, 6e6), row(OURS, "large", 20164, 5e6),
         row("SPH", "bar", 1407, 2e5), dict(code="MPM", case="small", error="no wheel")],
        [row(OURS, "small", 2304, 8e6), row(OURS, "large", 20164, 5e6),
         row("SPH", "bar", 1407, 4e5), dict(code="MPM", case="small", error="no wheel")],
    ]
    table = {r["code"]: r for r in peers.summarise(rounds)}
    # Against the 2,304-particle case, the nearest to 1,407: 30 and 20, median 25.
    assert table["SPH"]["ratio"] == pytest.approx(25.0)
    assert table["SPH"]["particle_steps_per_s"] == pytest.approx(3e5)
    assert table["MPM"]["error"] == "no wheel"
    assert table["MPM"]["rounds"] == 0


def test_median():
    assert peers.median([3.0, 1.0, 2.0]) == 2.0
    assert peers.median([4.0, 1.0, 2.0, 3.0]) == 2.5
