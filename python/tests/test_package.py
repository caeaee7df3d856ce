"""Tests of the Python package against the `tether` program it wraps.

The reference of every number is the `tether` program built from the same source (run as a
subprocess): the package must give the same trajectory, summary and modes, to the digits
`trajectory.csv` prints (13 significant digits, `{:.12e}`), and the same one-line errors.
Set TETHER_BIN to the program (default: target/release/tether of this repository, which
`cargo test --release` builds).
"""

import csv
import json
import os
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import tether_dae as td
from tether_dae import _native

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
PAPER = MODELS / "paper-single-tether.toml"
TETHER = Path(os.environ.get("TETHER_BIN", ROOT / "target" / "release" / "tether"))

# trajectory.csv prints 13 significant digits: agreement to 1e-11 relative (plus an absolute
# floor for values that are zero up to round-off) is agreement to the printed digits.
PRINTED_RTOL = 1e-11
PRINTED_ATOL = 1e-12


def tether(*args, check=True):
    assert TETHER.exists(), f"{TETHER} not found: build it with `cargo build --release` or set TETHER_BIN"
    return subprocess.run([str(TETHER), *map(str, args)], capture_output=True, text=True, check=check)


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, values = rows[0], np.array(rows[1:], dtype=float)
    return {name: values[:, i] for i, name in enumerate(header)}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """`tether simulate` of the paper scenario with the ANCF cable over 0.5 s."""
    out = tmp_path_factory.mktemp("cli")
    tether("simulate", PAPER, "--model", "ancf", "--t-end", "0.5", "--out", out)
    return read_csv(out / "trajectory.csv"), json.loads((out / "summary.json").read_text())


def test_simulate_returns_every_trajectory_column_as_the_program_writes_it(cli_run):
    columns, summary = cli_run
    run = td.simulate(PAPER, model="ancf", t_end=0.5)
    assert list(run.columns) == list(columns)
    for name, expected in columns.items():
        assert isinstance(run[name], np.ndarray) and run[name].dtype == np.float64
        np.testing.assert_allclose(run[name], expected, rtol=PRINTED_RTOL, atol=PRINTED_ATOL, err_msg=name)
    # The summary is summary.json's, but for the run's own wall time.
    assert set(run.summary) == set(summary)
    for key in ("status", "scenario", "peak_tension_chaser", "min_tension_chaser", "target_omega_end"):
        assert run.summary[key] == summary[key], key
    steps = run.summary["statistics"]["steps"]
    assert steps == summary["statistics"]["steps"] and steps > 0


def test_file_string_and_dict_give_the_same_scenario_and_run():
    text = PAPER.read_text()
    with open(PAPER, "rb") as f:
        tables = tomllib.load(f)
    keys = {"solver.t_end": 0.3}
    runs = [
        td.simulate(td.Scenario.from_file(PAPER, keys)),
        td.simulate(td.Scenario.from_toml(text, keys, origin=str(PAPER))),
        td.simulate(td.Scenario.from_dict(tables, keys, origin=str(PAPER))),
    ]
    names = {td.Scenario.from_dict(tables).name, td.Scenario.from_toml(text).name}
    assert names == {"paper-single-tether"}
    for run in runs[1:]:
        for name in runs[0].columns:
            np.testing.assert_array_equal(run[name], runs[0][name], err_msg=name)
    assert runs[0].t[-1] == pytest.approx(0.3, abs=1e-12)


def test_overrides_set_any_key_like_the_file_would():
    base = td.Scenario.from_file(PAPER)
    spun = base.with_overrides({"target": {"angular_velocity": [0.0, 0.0, 0.5]}, "solver.t_end": 0.1})
    run = td.simulate(spun)
    # Target |ω| at t = 0 is the override (the file has 0.3 rad/s).
    assert run["target_w"][0] == pytest.approx(0.5, rel=1e-12)
    assert td.simulate(base, t_end=0.1)["target_w"][0] == pytest.approx(0.3, rel=1e-12)
    # Numpy values are accepted.
    run = td.simulate(base, {"target.angular_velocity": np.array([0.0, 0.0, 0.4]), "solver.t_end": np.float64(0.1)})
    assert run["target_w"][0] == pytest.approx(0.4, rel=1e-12)


def test_modes_are_the_programs():
    expected = json.loads(tether("modes", PAPER, "--json").stdout)
    got = td.modes(PAPER)
    assert set(got) == set(expected)
    for key, value in expected.items():
        if isinstance(value, list):
            np.testing.assert_allclose(got[key], value, rtol=1e-15, err_msg=key)
        else:
            assert got[key] == value, key


@pytest.mark.parametrize(
    "key, value, field",
    [
        ("target.mass", -1.0, "target.mass"),
        ("tether.youngs_modulus", 0, "tether.youngs_modulus"),
        ("solver.integrator", "euler", "solver.integrator"),
        ("output.interval", 1e-300, "output.interval"),
    ],
)
def test_scenario_errors_are_the_programs_one_line(tmp_path, key, value, field):
    with pytest.raises(td.ScenarioError) as caught:
        td.Scenario.from_file(PAPER, {key: value})
    message = str(caught.value)
    assert "\n" not in message and f"`{field}" in message and str(PAPER) in message
    assert isinstance(caught.value, ValueError)
    # The program says the same of the same file.
    edited = tmp_path / "case.toml"
    edited.write_text(_native.set_keys(PAPER.read_text(), str(edited), [(key, td.toml_literal(value))]))
    cli = tether("simulate", edited, "--out", tmp_path / "out", check=False)
    assert cli.returncode == 1
    with pytest.raises(td.ScenarioError) as again:
        td.Scenario.from_file(edited)
    assert cli.stderr.strip() == f"error: {again.value}"


def test_missing_file_and_unknown_key_are_scenario_errors():
    with pytest.raises(td.ScenarioError, match="cannot read"):
        td.Scenario.from_file(MODELS / "no-such-file.toml")
    with pytest.raises(td.ScenarioError, match="unknown field `mas`"):
        td.Scenario.from_file(PAPER, {"target.mas": 1.0})
    with pytest.raises(td.ScenarioError, match="is a value, not a table"):
        td.Scenario.from_file(PAPER, {"target.mass.x": 1.0})
    with pytest.raises(TypeError):
        td.Scenario.from_file(PAPER, {"target.mass": object()})


def test_a_failed_run_raises_with_what_it_computed():
    with pytest.raises(td.SolveError) as caught:
        td.simulate(PAPER, {"solver.max_steps": 200, "solver.integrator": "rk4", "solver.step": 1e-5})
    error = caught.value
    assert isinstance(error, RuntimeError)
    assert "maximum number of steps (200)" in str(error) and "\n" not in str(error)
    run = error.run
    assert run.status == "failed" and run.summary["status"] == "failed"
    # 200 steps of 1e-5 s: the samples up to t = 2 ms (the file samples every 10 ms: t = 0 only).
    assert run.summary["statistics"]["t_reached"] == pytest.approx(2e-3, rel=1e-9)
    assert len(run) >= 1 and run.t[0] == 0.0


def test_the_gil_is_released_during_a_solve():
    """While a solve runs in one thread, Python code runs in another: the main thread's loop
    advances during the solve at a good part of its rate alone. (Were the GIL held, the loop
    would stand still for the whole native call, apart from at most one switch interval.)"""
    def spin(seconds):
        n, end = 0, time.perf_counter() + seconds
        while time.perf_counter() < end:
            n += 1
        return n

    rate = spin(0.2) / 0.2
    sc = td.Scenario.from_file(PAPER, {"model.kind": "ancf", "solver.t_end": 2.0})
    started, done = threading.Event(), threading.Event()

    def worker():
        started.set()
        td.simulate(sc)
        done.set()

    thread = threading.Thread(target=worker)
    thread.start()
    started.wait()
    n, t0 = 0, time.perf_counter()
    while not done.is_set():
        n += 1
        time.perf_counter()
    elapsed = time.perf_counter() - t0
    thread.join()
    assert elapsed > 0.05, f"the solve took {elapsed:.3f} s: too short to tell"
    # One switch interval (5 ms by default) is all a held GIL would leave the loop.
    held = rate * sys.getswitchinterval()
    assert n > 0.1 * rate * elapsed and n > 5 * held, (n, rate, elapsed)


def test_the_readme_example_runs(tmp_path):
    """The README's Python study, run as a user would from the repository root (here a copy
    of its models/), writes its plot."""
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Python") :]
    code = section[section.index("```python\n") + len("```python\n") :]
    code = code[: code.index("```")]
    assert "td.simulate" in code and len(code.strip().splitlines()) <= 12
    (tmp_path / "models").symlink_to(MODELS)
    env = dict(os.environ, MPLBACKEND="Agg")
    subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True, timeout=300)
    assert (tmp_path / "target-omega.png").stat().st_size > 1000
