"""Every example runs at a tiny size and its summary line is checked."""

import importlib.util
import pathlib
import re

import matplotlib
import pytest

import granusph
from granusph import validation

matplotlib.use("Agg")

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_material_point_example(tmp_path, capsys):
    load("material_point").main(["--output", str(tmp_path), "--increments", "40"])
    out = capsys.readouterr().out
    err = float(re.search(r"relative error ([0-9.e+-]+)", out).group(1))
    assert err < 1e-9
    assert (tmp_path / "triaxial_stress_path.png").exists()


def test_column_collapse_example(tmp_path, capsys):
    result = load("column_collapse_2d").main(
        ["--aspect", "1", "--dx", "0.04", "--until", "0.6", "--output", str(tmp_path)])
    out = capsys.readouterr().out
    line = re.search(r"d_inf/d0 = ([0-9.]+)\s+Lube ([0-9.]+)\s+relative error ([0-9.]+)%", out)
    assert line, out
    assert float(line.group(2)) == 2.2
    assert float(line.group(1)) == round(result["runout"], 3)
    assert "escaped 0, inside walls 0" in out
    assert (tmp_path / "column_collapse_a1.png").exists()


def test_column_example_scores_the_transition_against_the_band(tmp_path, capsys):
    """At the main job's a = 2, in the band 1.8 < a < 2.8 where Lube's branches do not
    meet, the runout is scored against the band between them (cases.md §1)."""
    result = load("column_collapse_2d").main(
        ["--aspect", "2", "--dx", "0.04", "--until", "0.3", "--output", str(tmp_path)])
    out = capsys.readouterr().out
    line = re.search(r"relative error ([0-9.]+)% \(scored against the band 3.400 to 4.016\)",
                     out)
    assert line, out
    error = validation.score_runout_2d(2.0, result["runout"])
    assert float(line.group(1)) == pytest.approx(100 * error, abs=0.051)


def test_axisymmetric_example(capsys):
    r = load("axisymmetric_collapse_3d").main(["--aspect", "0.5", "--dx", "0.05",
                                                "--until", "0.3"])
    out = capsys.readouterr().out
    line = re.search(r"r_inf/r0 = ([0-9.]+)\s+Lube ([0-9.]+)", out)
    assert line and float(line.group(2)) == 1.62
    assert float(line.group(1)) == round(r["runout"], 3)
    assert r["match"] == "compression_cone"
    assert f"99% of the mass within {r['mass_extent_99']:.3f} r0" in out


def test_axisymmetric_example_takes_the_mohr_coulomb_surface(capsys):
    r = load("axisymmetric_collapse_3d").main(["--aspect", "0.5", "--dx", "0.05",
                                                "--until", "0.2", "--match", "mohr_coulomb"])
    assert r["match"] == "mohr_coulomb"
    assert "match = mohr_coulomb" in capsys.readouterr().out


def test_flume_example(tmp_path, capsys):
    r = load("flume_impact").main(["--dx", "0.04", "--duration", "0.6",
                                   "--output", str(tmp_path)])
    out = capsys.readouterr().out
    assert re.search(r"peak force \(50 ms\) = [0-9.]+ N", out)
    assert f"{r['impulse_error']:.2%}" in out
    assert (f"{r['wedge_particles_at_peak']} particles at rest against the wall at the peak, "
            f"{r['wedge_particles']} at the end") in out
    assert (tmp_path / "flume" / "flume_force.png").exists()


def test_time_step_ensemble_example(capsys):
    r = load("time_step_ensemble").main(["--members", "2", "--dx", "0.04", "--until", "0.4",
                                         "--processes", "1"])
    out = capsys.readouterr().out
    a, b = (run["runout"] for run in r["runs"])
    change = r["change"]["runout"]
    assert f"| runout (d0) | {a:.4f} |" in out and f"| {b:.4f} |" in out
    assert f"{100 * change['relative']:+.2f}% | {100 * change['standard_error']:.2f}% |" in out
    assert "2 members a time step" in out


@pytest.mark.parametrize("name,args,named", [
    ("column_collapse_2d", ["--dx", "-0.05"], "`particle_spacing`"),
    ("column_collapse_2d", ["--output", __file__], "--output"),
    ("material_point", ["--output", __file__], "--output"),
    ("material_point", ["--increments", "0"], "--increments"),
    ("axisymmetric_collapse_3d", ["--dx", "0"], "`particle_spacing`"),
    ("flume_impact", ["--duration", "0.01", "--dx", "0.04"], "`duration`"),
    ("time_step_ensemble", ["--members", "1"], "`members`"),
])
def test_examples_refuse_bad_arguments_as_usage_errors(name, args, named, tmp_path, capsys,
                                                      monkeypatch):
    """A bad argument is a usage error (exit status 2, the parameter named) before any
    run, not a traceback after it: the simulation is never stepped."""
    def no_step(*_args, **_kw):
        raise AssertionError("stepped before refusing its arguments")

    monkeypatch.setattr(granusph.Simulation, "step", no_step)
    monkeypatch.setattr(granusph.Simulation, "run", no_step)
    monkeypatch.setattr(granusph.element_tests, "_solve_stretch", no_step)
    if "--output" not in args:
        args = args + (["--output", str(tmp_path)]
                       if name in ("column_collapse_2d", "material_point", "flume_impact")
                       else [])
    with pytest.raises(SystemExit) as info:
        load(name).main(args)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and named in err, err
