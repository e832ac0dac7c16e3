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
    # Round 2 is a slow spell for both codes: its rates halve, its ratio does not move.
    # A ratio of the medians (3e6 / 2.5e6) would read 1.2; the rounds' ratios read 1.5,
    # 1.5 and 1.0.
    rounds = [
        [row(OURS, "a", 2304, 3e6), row("MPM", "a", 2401, 2e6)],
        [row(OURS, "a", 2304, 1.5e6), row("MPM", "a", 2401, 1e6)],
        [row(OURS, "a", 2304, 4e6), row("MPM", "a", 2401, 4e6)],
    ]
    table = {r["code"]: r for r in peers.summarise(rounds)}
    assert table[OURS]["particle_steps_per_s"] == 3e6
    assert table["MPM"]["particle_steps_per_s"] == 2e6
    assert table["MPM"]["ratio"] == pytest.approx(1.5)
    assert (table["MPM"]["ratio_low"], table["MPM"]["ratio_high"]) == (1.0, 1.5)
    assert "ratio" not in table[OURS]
    assert table["MPM"]["rounds"] == 3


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
