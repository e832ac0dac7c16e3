"""Every example runs at a tiny size and its summary line is checked."""

import importlib.util
import pathlib
import re

import matplotlib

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
