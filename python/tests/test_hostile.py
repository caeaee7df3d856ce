"""Hostile input to the Python package, as a new user in a notebook would give it: numbers that
are NaN or not numbers, sweep arguments of the wrong type, controllers that raise or return
nonsense, and Ctrl-C in the middle of a long run or sweep. Each is one clear exception naming
the argument (or the run's one-line error), never a hang, a crash or a silent default; an
interrupted run or sweep raises ``KeyboardInterrupt`` promptly with what it computed."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import tether_dae as td
import tether_dae.sweep as ts

from test_control import BASE as REEL  # the paper's spun tether with a reel, dumbbell

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "models" / "paper-single-tether.toml"
SPEC_300 = ROOT / "sweeps" / "paper-dumbbell-300.toml"
NAN = float("nan")


@pytest.mark.parametrize(
    "keywords, field",
    [
        ({"t_end": NAN}, "solver.t_end"),
        ({"rtol": NAN}, "solver.rtol"),
        ({"overrides": {"chaser.mass": NAN}}, "chaser.mass"),
        ({"overrides": {"target.angular_velocity": [0.0, NAN, 0.1]}}, "target.angular_velocity"),
    ],
)
def test_nan_where_a_scenario_number_is_expected_is_a_scenario_error_naming_the_field(keywords, field):
    with pytest.raises(td.ScenarioError) as caught:
        td.simulate(PAPER, **keywords)
    message = str(caught.value)
    assert f"field `{field}`" in message and "NaN" in message and "\n" not in message, message


@pytest.mark.parametrize(
    "call, error, words",
    [
        (lambda: td.simulate(PAPER, t_end=object()), TypeError, "no TOML value for <object"),
        (lambda: td.simulate(PAPER, REEL, controller=lambda m: 0.0, control_period="0.1"), TypeError, "control_period = '0.1': must be a number"),
        (lambda: td.simulate(PAPER, REEL, controller=lambda m: 0.0, control_period=True), TypeError, "control_period = True: must be a number"),
        (lambda: td.simulate(PAPER, REEL, controller=lambda m: 0.0, control_period=NAN), ValueError, "control_period = NaN: give a period in s"),
        (lambda: td.simulate(PAPER, REEL, controller=lambda m: 0.0, control_period=-0.1), ValueError, "control_period = -0.1: give a period in s"),
        (lambda: td.simulate(PAPER, REEL, control_period=0.1), ValueError, "control_period = 0.1 without a controller"),
        (lambda: td.modes(PAPER, NAN), TypeError, "count = nan: must be an integer >= 1"),
        (lambda: td.modes(PAPER, "3"), TypeError, "count = '3': must be an integer >= 1"),
        (lambda: td.modes(PAPER, 2.5), TypeError, "count = 2.5: must be an integer >= 1"),
        (lambda: td.modes(PAPER, 0), ValueError, "count = 0: must be an integer >= 1"),
    ],
)
def test_arguments_of_the_wrong_type_or_nan_are_errors_naming_the_argument(call, error, words):
    with pytest.raises(error) as caught:
        call()
    assert words in str(caught.value), str(caught.value)


@pytest.fixture(scope="module")
def sweep():
    return ts.Sweep(SPEC_300)


class InlineClient:
    """The part of a Dask client `Sweep.run_dask` uses, running the tasks here."""

    def map(self, task, items, pure=True, **keywords):
        return [task(item, **keywords) for item in items]

    def gather(self, futures):
        return futures


@pytest.mark.parametrize(
    "call, error, words",
    [
        (lambda s: ts.Sweep(3), TypeError, "not int"),
        (lambda s: s.run(jobs=-1), ValueError, "jobs = -1: must be an integer >= 0"),
        (lambda s: s.run(jobs=1.5), TypeError, "jobs = 1.5: must be an integer >= 0"),
        (lambda s: s.run(jobs="2"), TypeError, "jobs = '2': must be an integer >= 0"),
        (lambda s: s.run(jobs=NAN), TypeError, "jobs = nan: must be an integer >= 0"),
        (lambda s: s.run_dask(InlineClient(), batch_size=NAN), TypeError, "batch_size = nan: must be an integer >= 1"),
        (lambda s: s.run_dask(InlineClient(), batch_size="3"), TypeError, "batch_size = '3': must be an integer >= 1"),
        (lambda s: s.run_dask(InlineClient(), batch_size=-2), ValueError, "batch_size = -2: must be an integer >= 1"),
        (lambda s: ts.run_case(s.cases[0], [1.0, NAN]), ValueError, "report_times[1] = nan: must be finite and >= 0 (s)"),
        (lambda s: ts.run_case(s.cases[0], [-1.0]), ValueError, "report_times[0] = -1.0: must be finite and >= 0 (s)"),
        (lambda s: ts.run_case(s.cases[0], "1.0"), TypeError, "report_times = '1.0': must be a sequence of times (s)"),
        (lambda s: ts.run_case(3, [1.0]), TypeError, "case_json = 3: must be the JSON text of a case"),
        (lambda s: ts.run_case("{", [1.0]), td.ScenarioError, "not a sweep case"),
    ],
)
def test_sweep_arguments_of_the_wrong_type_or_nan_are_errors_naming_the_argument(sweep, call, error, words):
    with pytest.raises(error) as caught:
        call(sweep)
    assert words in str(caught.value), str(caught.value)


@pytest.mark.parametrize(
    "returned, words",
    [
        (None, "its call returned None, not a float or a one-element array"),
        (float("inf"), "commanded a reel rate of inf m/s"),
        (np.array([[0.1]]), "not a float or a one-element array"),
        (np.array([]), "returned 0 numbers, not one"),
        ([NAN], "commanded a reel rate of NaN m/s"),
    ],
)
def test_a_controller_returning_no_rate_fails_the_run_in_one_line(returned, words):
    with pytest.raises(td.SolveError) as caught:
        td.simulate(PAPER, REEL, controller=lambda m: returned, control_period=0.1)
    message = str(caught.value)
    assert words in message and "\n" not in message, message
    assert caught.value.run.status == "failed"


def test_a_controller_that_takes_no_measurement_fails_the_run_naming_the_type_error():
    with pytest.raises(td.SolveError, match="its call raised TypeError: .*takes 0 positional arguments"):
        td.simulate(PAPER, REEL, controller=lambda: 0.0, control_period=0.1)


@pytest.mark.parametrize("exception", [KeyboardInterrupt, SystemExit])
def test_a_controller_raising_keyboard_interrupt_or_system_exit_stops_the_run_with_its_samples(exception):
    def law(m):
        if m[0] >= 0.5:
            raise exception()
        return 0.1

    with pytest.raises(exception) as caught:
        td.simulate(PAPER, REEL, controller=law, control_period=0.1)
    run = caught.value.run
    assert run.status == "interrupted"
    assert run.error == f"interrupted by {exception.__name__} at t = 0.500000 s"
    assert run.summary["status"] == "interrupted"
    assert run["t"][-1] == pytest.approx(0.5)
    assert run["deployed_length"][-1] == pytest.approx(2.25 + 0.1 * 0.5, abs=1e-12)


def ctrl_c_after(seconds):
    """Sends SIGINT to this process after `seconds`, as Ctrl-C in a terminal or a notebook's
    interrupt button does; returns the thread. A process started with SIGINT ignored (a
    background job of a non-interactive shell: `cmd &` in a script) gets no KeyboardInterrupt
    from Python, so Python's own handler is put in place first, as in a terminal."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    return timer


@pytest.mark.parametrize("controlled", [False, True], ids=["built-in", "python-controller"])
def test_ctrl_c_stops_a_long_run_promptly_with_the_samples_so_far(controlled):
    # Minutes of wall time if nothing stopped them: ANCF by RK4 over 600 s, or the reel setup
    # over 20,000 s with a controller called every 20 ms.
    if controlled:
        keywords = dict(overrides={**REEL, "solver.t_end": 20000.0}, controller=lambda m: 0.0, control_period=0.02)
    else:
        keywords = dict(model="ancf", integrator="rk4", t_end=600.0)
    timer = ctrl_c_after(0.5)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt) as caught:
        td.simulate(PAPER, **keywords)
    took = time.monotonic() - start
    timer.join()
    assert took < 5.0, f"the run went on for {took:.1f} s after Ctrl-C at 0.5 s"
    run = caught.value.run
    assert run.status == "interrupted" and run.summary["status"] == "interrupted"
    assert run.error.startswith("interrupted by KeyboardInterrupt at t = ")
    assert 0.0 < run["t"][-1] < run.summary["statistics"]["t_reached"] + 1e-9
    assert np.all(np.diff(run.t) > 0) and np.all(np.isfinite(run["target_w"]))


def test_ctrl_c_stops_a_local_sweep_promptly_with_every_row(tmp_path):
    # Eight ANCF cases by RK4 over 30 s each: about 7 s of wall time per case.
    spec = tmp_path / "long.toml"
    spec.write_text(
        f'base = "{PAPER}"\n'
        "report_times = [1.0]\n"
        "[set]\n"
        'model.kind = "ancf"\n'
        'solver.integrator = "rk4"\n'
        "solver.t_end = 30.0\n"
        "[[parameter]]\n"
        'key = "target.angular_velocity[2]"\n'
        "range = { start = 0.05, stop = 0.4, count = 8 }\n"
    )
    sweep = ts.Sweep(spec)
    timer = ctrl_c_after(0.5)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt) as caught:
        sweep.run(jobs=2)
    took = time.monotonic() - start
    timer.join()
    assert took < 5.0, f"the sweep went on for {took:.1f} s after Ctrl-C at 0.5 s"
    result = caught.value.result
    statuses = [row["status"] for row in result.rows]
    assert [row["index"] for row in result.rows] == list(range(8))
    assert statuses[:2] == ["interrupted by SIGINT"] * 2, statuses
    assert statuses[2:] == ["not run: interrupted by SIGINT"] * 6, statuses
    assert 0.0 < result.rows[0]["t_reached"] < 30.0
    assert result.csv.count("\n") == 9  # the header and every case
