"""The benchmark command: the throughput table and the speed-against-error table."""

import json

import pytest

from granusph import benchmark, validation


def test_bench_writes_throughput_and_speed_against_error(tmp_path, capsys):
    out = tmp_path / "bench.json"
    benchmark.main(["--quick", "--threads", "1", "--seconds", "0.05", "--sizes", "1000",
                    "--output", str(out)])
    data = json.loads(out.read_text())
    assert [(r["dim"], r["threads"]) for r in data["throughput"]] == [(2, 1), (3, 1)]
    for r in data["throughput"]:
        assert r["particle_steps_per_s"] > 0
        assert r["ns_per_particle_step"] == pytest.approx(1e9 / r["particle_steps_per_s"])
    rows = data["accuracy"]
    assert [r["particle_spacing"] for r in rows] == list(benchmark.ACCURACY_SPACINGS_QUICK)
    # d0 = 0.2 m, a = 2, a half column: (d0/dx) x (2 d0/dx) particles.
    assert [r["particles"] for r in rows] == [50, 200]
    for r in rows:
        assert r["runout_error"] == pytest.approx(validation.score_runout_2d(2.0, r["runout"]))
        assert r["height_error"] == pytest.approx(abs(r["height"] - r["height_law"])
                                                  / r["height_law"])
        assert 0 < r["mass_extent_90"] < r["mass_extent_99"]
        assert r["wall_time_s"] > 0 and r["steps"] > 0
    printed = capsys.readouterr().out
    assert "99% mass/d0" in printed and "p-steps/s" in printed
