"""A Python callable as the controller of a run (`td.simulate(..., controller=f,
control_period=T)`): the same law in Python and in the scenario's `[control]` gives the same
run bit for bit, and a callable that raises or returns no number stops the run in one line
with what it computed kept."""

from pathlib import Path

import numpy as np
import pytest

import tether_dae as td

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "models" / "paper-single-tether.toml"

# The paper's tether spun at 1 rad/s from a settled start with a reel at the chaser (7.19 N at
# the reel), as in tests/control.rs; the dumbbell for speed.
BASE = {
    "model.kind": "dumbbell",
    "target.angular_velocity": [0.0, 0.0, 0.0],
    "initial.assembly_angular_velocity": [0.0, 0.0, 1.0],
    "initial.settle": "relative-equilibrium",
    "solver.t_end": 2.0,
    "output.interval": 0.05,
    "reel.capacity": 100.0,
}
TENSION = td.MEASUREMENT_NAMES.index("tension")


def proportional(m):
    """The built-in tension law's arithmetic with T* = 5 N, k_p = 0.1 m/s per N, ±0.5 m/s."""
    return np.array([min(max(0.1 * (m[TENSION] - 5.0), -0.5), 0.5)])


def test_a_python_law_gives_the_built_in_laws_run_bit_for_bit():
    built_in = td.simulate(
        PAPER,
        {
            **BASE,
            "control.period": 0.02,
            "control.law": "tension",
            "control.set_point": 5.0,
            "control.gain": 0.1,
            "control.max_rate": 0.5,
        },
    )
    python = td.simulate(PAPER, BASE, controller=proportional, control_period=0.02)
    assert python.updates == 100  # t = 0, 0.02, …, 1.98 s: none at the run's end
    for name in ("t", "tension_chaser", "deployed_length", "reel_rate", "target_x"):
        assert np.array_equal(python[name], built_in[name]), name
    assert python["deployed_length"][-1] > 2.3  # the reel paid out


def test_a_callable_that_raises_stops_the_run_in_one_line_and_keeps_the_samples():
    def failing(m):
        if m[0] >= 0.5:
            raise ValueError("the sensor is gone")
        return 0.1

    with pytest.raises(td.SolveError) as caught:
        td.simulate(PAPER, BASE, controller=failing, control_period=0.1)
    message = str(caught.value)
    assert "the Python controller failed at t = 0.500000 s" in message
    assert "ValueError: the sensor is gone" in message and "\n" not in message
    run = caught.value.run
    assert run["t"][-1] == pytest.approx(0.5)
    assert run["deployed_length"][-1] == pytest.approx(2.25 + 0.1 * 0.5, abs=1e-12)


@pytest.mark.parametrize(
    "returned, words",
    [
        (float("nan"), "commanded a reel rate of NaN m/s"),
        ("fast", "not a float or a one-element array"),
        (np.array([0.1, 0.2]), "returned 2 numbers, not one"),
    ],
)
def test_a_callable_that_returns_no_rate_stops_the_run_in_one_line(returned, words):
    with pytest.raises(td.SolveError, match=words):
        td.simulate(PAPER, BASE, controller=lambda m: returned, control_period=0.1)


def test_a_controller_needs_a_reel_for_a_rate_and_a_period():
    no_reel = {k: v for k, v in BASE.items() if not k.startswith("reel.")}
    # Before the thrust channel the scenario itself was refused; now a rate commanded without
    # a reel fails the run at the first update, samples kept.
    with pytest.raises(td.SolveError, match=r"commanded a reel rate, but the system has no \[reel\]") as caught:
        td.simulate(PAPER, no_reel, controller=proportional, control_period=0.1)
    assert len(caught.value.run["t"]) == 1
    with pytest.raises(ValueError, match="give a period in s"):
        td.simulate(PAPER, BASE, controller=proportional)
    with pytest.raises(TypeError, match="must be a callable"):
        td.simulate(PAPER, BASE, controller=3.0, control_period=0.1)


# The distance-keeping case of tests/control.rs: the paper's bodies at rest 2.5 m apart (the
# tether slack), the chaser's thrust holding d* = 2.6 m with tau = 0.5 s, at most 10 N. ANCF:
# the chaser's mass is the file's (the dumbbell adds half the tether's to it).
DISTANCE = {
    "model.kind": "ancf",
    "model.ancf_elements": 4,
    "target.angular_velocity": [0.0, 0.0, 0.0],
    "target.position": [2.5, 0.0, 0.0],
    "solver.t_end": 2.0,
    "output.interval": 0.05,
}
CHASER_MASS = 10.0  # kg, models/paper-single-tether.toml
NAME = {n: i for i, n in enumerate(td.MEASUREMENT_NAMES)}


def distance_keeping(m):
    """The built-in law's arithmetic (control::DistanceKeeping), in the same operation order."""
    tau, set_point, most = 0.5, 2.6, 10.0
    u = CHASER_MASS * ((set_point - m[NAME["distance"]]) / (tau * tau) - 2.0 * m[NAME["distance_rate"]] / tau)
    u = min(max(u, -most), most)
    d = [m[NAME["direction_x"]], m[NAME["direction_y"]], m[NAME["direction_z"]]]
    return {"chaser_force": [-d[0] * u, -d[1] * u, -d[2] * u]}


def test_a_python_thrust_law_gives_the_built_in_distance_keeping_run_bit_for_bit():
    built_in = td.simulate(
        PAPER,
        {
            **DISTANCE,
            "control.period": 0.01,
            "control.law": "distance",
            "control.set_point": 2.6,
            "control.time_constant": 0.5,
            "control.max_force": 10.0,
        },
    )
    python = td.simulate(PAPER, DISTANCE, controller=distance_keeping, control_period=0.01)
    assert python.updates == 200
    for name in ("t", "chaser_x", "target_x", "control_force", "tension_chaser"):
        assert np.array_equal(python[name], built_in[name]), name
    assert python["control_force"].max() > 1.0  # the thrust acted


def test_the_measurement_names_every_field_and_agrees_with_the_trajectory():
    seen = []

    def record(m):
        seen.append(np.array(m))
        return {}

    run = td.simulate(PAPER, DISTANCE, controller=record, control_period=0.05)
    assert len(td.MEASUREMENT_NAMES) == 23 and all(len(m) == 23 for m in seen)
    for m, row in zip(seen, range(len(run["t"]))):
        assert m[NAME["t"]] == run["t"][row]
        d = np.array([run["target_" + a][row] - run["chaser_" + a][row] for a in "xyz"])
        unit = [m[NAME["direction_" + a]] for a in "xyz"]
        assert m[NAME["distance"]] == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert unit == pytest.approx(d / np.linalg.norm(d), abs=1e-12)
        # Bodies at rest in line along x: the span is the distance less both attachments'
        # offsets (0.3 m and 0.2 m), the tether pulls the target along -x from its -x face.
        assert m[NAME["span"]] == pytest.approx(m[NAME["distance"]] - 0.5, abs=1e-9)
        lever = [m[NAME["target_lever_" + a]] for a in "xyz"]
        pull = [m[NAME["tether_direction_" + a]] for a in "xyz"]
        assert lever == pytest.approx([-0.2, 0.0, 0.0], abs=1e-12)
        assert pull == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)


def test_a_held_chaser_torque_changes_the_angular_momentum_at_its_rate():
    """A body-frame torque about z on a planar run (every rotation about z) is the inertial
    torque: the system's angular momentum H_z grows at exactly that rate (the tether's and the
    joints' moments are internal), from the first update at t = 0."""
    torque = 0.01  # N m

    def twist(m):
        return {"chaser_torque": [0.0, 0.0, torque]}

    run = td.simulate(PAPER, {"model.kind": "dumbbell", "solver.t_end": 1.0, "output.interval": 0.1},
                      controller=twist, control_period=0.1, integrator="rk4")
    h = run["angular_momentum_z"]
    assert h - h[0] == pytest.approx(torque * run["t"], abs=1e-12)
    assert np.all(run["control_torque"] == torque)  # the held torque's magnitude, every sample
    assert run["angular_momentum_x"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "returned, words",
    [
        ({"chaser_force": [1.0, 2.0]}, "returned 2 numbers for chaser_force"),
        ({"chaser_torque": "spin"}, "for chaser_torque .*, not three numbers"),
        ({"thrust": [0.0, 0.0, 1.0]}, 'the key "thrust": keys are reel_rate, chaser_force'),
        ({"chaser_force": [float("nan"), 0.0, 0.0]}, r"commanded a chaser force of \[NaN, 0, 0\] N"),
        ({"chaser_torque": [0.0, float("inf"), 0.0]}, r"commanded a chaser torque of \[0, inf, 0\]"),
        ({"commanded_tension": float("nan")}, "commanded_tension = NaN, not a finite number"),
    ],
)
def test_a_dict_of_commands_with_a_wrong_entry_stops_the_run_in_one_line(returned, words):
    with pytest.raises(td.SolveError, match=words):
        td.simulate(PAPER, DISTANCE, controller=lambda m: returned, control_period=0.1)


def test_a_reel_rate_beside_the_reels_schedules_stops_the_run():
    scheduled = {**BASE, "reel.payout": [{"rate": 0.1, "start": 0.0, "ramp": 0.1}]}
    with pytest.raises(td.SolveError, match=r"follows its \[\[reel.payout\]\] schedules"):
        td.simulate(PAPER, scheduled, controller=proportional, control_period=0.1)
    # A thrust-only controller beside the schedules runs.
    run = td.simulate(PAPER, scheduled, controller=lambda m: {"chaser_force": [0.0, 0.0, 0.0]}, control_period=0.1)
    assert run["deployed_length"][-1] > 2.25
