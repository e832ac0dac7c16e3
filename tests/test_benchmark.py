"""The benchmark command: the throughput table and the speed-against-error table."""

import json

import numpy as np
import pytest

from granusph import benchmark, validation


def test_bench_writes_throughput_and_speed_against_error(tmp_path, capsys):
    out = tmp_path / "bench.json"
    benchmark.main(["--quick", "--threads", "1", "--seconds", "0.05", "--sizes", "1000",
                    "--scaling-rounds", "1", "--flatness-rounds", "1", "--output", str(out)])
    data = json.loads(out.read_text())
    assert [(r["dim"], r["threads"]) for r in data["throughput"]] == [(2, 1), (3, 1)]
    # The flatness table: one size a dimension, so each reads flat by definition.
    assert [(r["dim"], r["threads"], len(r["rows"])) for r in data["flatness"]] == [
        (2, 1, 1), (3, 1, 1)]
    assert all(r["flatness"] == 1.0 for r in data["flatness"])
    # The quick scaling table: the 2D case of about 1,000 particles, one round.
    [scaling] = data["scaling"]
    assert (scaling["dim"], scaling["threads"], len(scaling["rounds"])) == (2, 2, 1)
    assert scaling["identical"] is True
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
    assert "99% mass/d0" in printed and "p-steps/s" in printed and "memory probe" in printed
    assert "flatness" in printed


def test_bench_times_the_3d_cases_with_stored_kernel_gradients_on_request(tmp_path):
    """``--store-kernel-gradients`` reaches the 3D cases' simulations (each case runs in
    a process of its own) and is recorded in their rows; 2D always stores them."""
    for flag in (False, True):
        out = tmp_path / f"bench-{flag}.json"
        benchmark.main(["--quick", "--threads", "1", "--seconds", "0.02", "--sizes", "1000",
                        "--scaling-rounds", "0", "--no-accuracy", "--output", str(out)]
                       + (["--store-kernel-gradients"] if flag else []))
        rows = json.loads(out.read_text())["throughput"]
        assert [(r["dim"], r["stored_kernel_gradients"]) for r in rows] == [(2, True), (3, flag)]


def test_seed_case_spacing_gives_the_seeds_particle_count():
    """The seed's largest case had 177,484 particles whole (Table 2); the lattice at
    :data:`benchmark.SEED_CASE_SPACING` holds 177,316 (0.1% fewer), a quarter of them
    between the mirror planes."""
    from granusph import scenes

    dx = benchmark.SEED_CASE_SPACING
    whole = scenes.cylinder((0.0, 0.0), 0.2, 4.0 * 0.2, dx)
    assert len(whole) == 177_316
    assert np.count_nonzero((whole[:, 0] > 0) & (whole[:, 1] > 0)) == 44_329


def test_seed_case_steps_the_a4_cylinder_in_pieces_and_projects_the_seeds_steps():
    """Coarse (dx = 0.04 m), a few steps: the pieces add up to the steps, the rate is the
    particle-steps over the stepping time, and the projection is the seed's 50,000
    steps at that rate, compared with the form's target."""
    r = benchmark.seed_case("quarter", steps=25, chunks=3, threads=1, particle_spacing=0.04)
    w = benchmark.seed_case("whole", steps=5, chunks=1, threads=1, particle_spacing=0.04)
    assert [p["steps"] for p in r["pieces"]] == [8, 8, 9]
    assert r["wall_time_s"] == pytest.approx(sum(p["wall_time_s"] for p in r["pieces"]))
    assert r["particle_steps_per_s"] == pytest.approx(
        r["particles"] * 25 / r["wall_time_s"])
    assert r["projected_s"] == pytest.approx(
        r["particles"] * benchmark.SEED_CASE_STEPS / r["particle_steps_per_s"])
    assert r["meets_target"] == (r["projected_s"] <= 900.0)
    assert (r["target_s"], w["target_s"]) == (900.0, 3600.0)
    assert r["time_s"] == pytest.approx(25 * r["pieces"][0]["time_s"] / 8)
    # The lattice lies half a spacing off the mirror planes: the quarter is a quarter.
    assert w["particles"] == 4 * r["particles"]
    # After a few steps the runout is still the lattice's edge, within a spacing of r0.
    assert 0.75 < r["runout"] < 1.15 and 0.75 < w["runout"] < 1.15
    assert (r["projected"], r["stored_kernel_gradients"]) == (True, False)
    assert r["aspect"] == pytest.approx(4.0, abs=0.04 / 0.2)
    assert len(r["compute_probe"]) == 2 and min(r["compute_probe"]) > 0


def test_bench_seed_case_writes_its_row(tmp_path, capsys):
    out = tmp_path / "seed.json"
    benchmark.main(["--seed-case", "quarter", "--seed-steps", "4", "--threads", "1",
                    "--output", str(out)])
    r = json.loads(out.read_text())["seed_case"]
    assert (r["form"], r["steps"], r["threads"], r["particles"]) == ("quarter", 4, 1, 44_329)
    assert [p["steps"] for p in r["pieces"]] == [1, 1, 1, 1]
    assert "projected from 4 steps" in capsys.readouterr().out


def test_scaling_case_steps_both_copies_alike_and_summarises_its_rounds():
    r = benchmark.scaling_case(2, 200, rounds=3, seconds=0.02, probe_seconds=0.01,
                               probe_megabytes=8)
    # Results do not depend on the thread count: the one- and two-thread copies, stepped
    # alike, end the same bit for bit.
    assert r["identical"] is True
    assert r["threads"] == 2 and r["steps"] >= 3 and len(r["rounds"]) == 3
    for k in r["rounds"]:
        assert k["ns_one_thread"] > 0 and k["ns_threads"] > 0
        assert k["scaling"] == pytest.approx(k["ns_one_thread"] / k["ns_threads"])
        assert np.isfinite(k["probe"]) and k["probe"] > 0
        assert np.isfinite(k["memory_probe"]) and k["memory_probe"] > 0
    assert r["scaling"] == pytest.approx(sorted(k["scaling"] for k in r["rounds"])[1])
    assert r["best_of"] == pytest.approx(min(k["ns_one_thread"] for k in r["rounds"])
                                         / min(k["ns_threads"] for k in r["rounds"]))


def test_whole_machine_rounds_are_those_whose_probes_both_read_near_the_thread_count(
        monkeypatch):
    # Compute probes read before and after each round, in order: round 0 (2.0, 1.95),
    # round 1 (2.0, 1.5), round 2 (1.2, 2.0), round 3 (1.91, 1.99). Only rounds 0 and 3
    # have both readings at least 0.95 x 2 threads.
    readings = iter([2.0, 1.95, 2.0, 1.5, 1.2, 2.0, 1.91, 1.99])
    monkeypatch.setattr(benchmark, "compute_ceiling", lambda threads, seconds: next(readings))
    monkeypatch.setattr(benchmark, "memory_ceiling", lambda threads, megabytes, seconds: 1.0)
    r = benchmark.scaling_case(2, 200, rounds=4, seconds=0.02)
    assert [k["probe"] for k in r["rounds"]] == [1.95, 1.5, 1.2, 1.91]
    assert r["whole_machine_rounds"] == 2
    scalings = [k["scaling"] for k in r["rounds"]]
    assert r["scaling_whole_machine"] == pytest.approx((scalings[0] + scalings[3]) / 2)
    assert r["probe"] == pytest.approx((1.5 + 1.91) / 2)


def test_probes_refuse_bad_input_by_name():
    from granusph import _core
    from granusph.errors import ParameterError

    for call, name in [(lambda: _core.compute_probe(0, 10), "threads"),
                       (lambda: _core.compute_probe(1, 0), "iterations"),
                       (lambda: _core.memory_probe(1, 0, 1), "megabytes"),
                       (lambda: _core.memory_probe(1, 1, 0), "passes")]:
        with pytest.raises(ParameterError) as e:
            call()
        assert e.value.parameter == name
    with pytest.raises(ValueError, match="threads"):
        benchmark.compute_ceiling(0)
    with pytest.raises(ValueError, match="megabytes"):
        benchmark.memory_ceiling(2, megabytes=0)
    with pytest.raises(ValueError, match="rounds"):
        benchmark.scaling_case(2, 200, rounds=0)
    with pytest.raises(ValueError, match="probe_seconds"):
        benchmark.scaling_case(2, 200, probe_seconds=0)
    with pytest.raises(ParameterError) as e:
        _core.compute_probe(-1, 10)
    assert e.value.parameter == "threads"
    with pytest.raises(ParameterError) as e:
        _core.memory_probe(8, 4096, 1)
    assert e.value.parameter == "megabytes"
    with pytest.raises(SystemExit):
        benchmark.main(["--scaling-rounds", "-1"])


def test_a_probe_on_one_thread_reads_about_one():
    # t(1) / t(1): the same work twice on one thread, so 1 up to the machine's noise.
    # The median of five readings, within a factor of two: a probe whose two runs did
    # different work (none, or twice as much) leaves that band; one slow reading on a
    # shared machine does not.
    compute = [benchmark.compute_ceiling(1, seconds=0.02) for _ in range(5)]
    memory = [benchmark.memory_ceiling(1, megabytes=64, seconds=0.02) for _ in range(5)]
    assert 0.5 < np.median(compute) < 2, compute
    assert 0.5 < np.median(memory) < 2, memory


def test_flatness_case_times_the_same_early_steps_at_every_size():
    """Each size has one value a round, from fresh scenes stepped alike; the summary is
    the median, the best-of and the whole-machine median of those values, and the
    flatness the largest of the sizes' values over the smallest."""
    r = benchmark.flatness_case(2, [100, 400], threads=2, rounds=3, steps=3, warm=2,
                                min_seconds=0.0, probe_seconds=0.01)
    assert (r["dim"], r["threads"], r["steps"], r["warm"]) == (2, 2, 3, 2)
    small, large = r["rows"]
    assert small["particles"] < large["particles"]
    for row in r["rows"]:
        values = [k["ns_per_particle_step"] for k in row["rounds"]]
        assert len(values) == 3 and all(v > 0 for v in values)
        assert all(k["repeats"] == 1 and k["probe"] > 0 for k in row["rounds"])
        assert row["ns_per_particle_step"] == pytest.approx(float(np.median(values)))
        assert row["ns_best_of"] == min(values)
        whole = [k["ns_per_particle_step"] for k in row["rounds"]
                 if k["probe"] >= benchmark.WHOLE_MACHINE * 2]
        assert row["whole_machine_rounds"] == len(whole)
    medians = [row["ns_per_particle_step"] for row in r["rows"]]
    assert r["flatness"] == pytest.approx(max(medians) / min(medians))
    best = [row["ns_best_of"] for row in r["rows"]]
    assert r["flatness_best_of"] == pytest.approx(max(best) / min(best))


@pytest.mark.parametrize("bad", [dict(sizes=[]), dict(sizes=[0]), dict(rounds=0),
                                 dict(steps=0), dict(warm=-1), dict(threads=0),
                                 dict(min_seconds=-1.0), dict(probe_seconds=0.0)])
def test_flatness_case_refuses_bad_input_by_name(bad):
    args = dict(sizes=[100], rounds=1, steps=1)
    args.update(bad)
    name = next(iter(bad))
    with pytest.raises(ValueError, match=f"`{name}`"):
        benchmark.flatness_case(2, args.pop("sizes"), **args)


def test_bench_flatness_table_with_sizes_that_leave_out_the_scaling_cases(tmp_path, capsys):
    """``--sizes`` without the scaling table's sizes, with the flatness table: the run
    says there is no scaling table and goes on to the flatness table and the JSON (the
    note about the scaling table's sizes had overwritten the sizes the flatness table
    used, which then failed after the whole throughput table)."""
    out = tmp_path / "bench.json"
    benchmark.main(["--threads", "1", "--seconds", "0.02", "--sizes", "1000",
                    "--flatness-rounds", "1", "--no-accuracy", "--output", str(out)])
    data = json.loads(out.read_text())
    assert data["scaling"] == []
    assert [(r["dim"], [row["particles"] for row in r["rows"]]) for r in data["flatness"]] == [
        (2, [1024]), (3, [1056])]
    assert "no scaling table" in capsys.readouterr().out
