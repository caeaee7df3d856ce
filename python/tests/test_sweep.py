"""Sweeps from Python, here and on a Dask cluster, against `tether sweep`.

The reference is `tether sweep` on the same spec (its `sweep.csv`): the local run (Rust
threads) and the Dask run (a LocalCluster of two worker processes, one task per case) must give
byte-identical CSV text, since every case is deterministic and the CSV carries no wall times.
"""

import os
import subprocess
from pathlib import Path

import pytest

import tether_dae as td
import tether_dae.sweep as ts

ROOT = Path(__file__).resolve().parents[2]
TETHER = Path(os.environ.get("TETHER_BIN", ROOT / "target" / "release" / "tether"))
SPEC_300 = ROOT / "sweeps" / "paper-dumbbell-300.toml"


def cli_csv(spec, out):
    assert TETHER.exists(), f"{TETHER} not found: build it with `cargo build --release` or set TETHER_BIN"
    done = subprocess.run([str(TETHER), "sweep", str(spec), "--out", str(out)], capture_output=True, text=True)
    return done, (out / "sweep.csv").read_text()


@pytest.fixture(scope="module")
def failing_spec(tmp_path_factory):
    """40 cases of the paper's lumped-mass model over 0.05 s; case 7 has a step budget of 3
    and must fail while the others complete."""
    folder = tmp_path_factory.mktemp("spec")
    spec = folder / "mixed.toml"
    spec.write_text(
        f'base = "{ROOT / "models" / "paper-single-tether.toml"}"\n'
        'combine = "zip"\n'
        "report_times = [0.05]\n"
        "[set]\n"
        'model.kind = "lumped-mass"\n'
        "solver.t_end = 0.05\n"
        "[[parameter]]\n"
        'key = "target.angular_velocity[2]"\n'
        "range = { start = 0.05, stop = 0.4, count = 40 }\n"
        "[[parameter]]\n"
        'key = "solver.max_steps"\n'
        f"values = [{', '.join('3' if i == 7 else '1000000' for i in range(40))}]\n"
    )
    return spec


def test_a_local_sweep_is_the_programs(tmp_path):
    sweep = ts.Sweep(SPEC_300)
    assert len(sweep) == 300 and sweep.name == "paper-dumbbell-300"
    local = sweep.run()
    done, expected = cli_csv(SPEC_300, tmp_path / "cli")
    assert done.returncode == 0, done.stderr
    assert local.csv == expected
    assert not local.failed and len(local.rows) == 300
    assert sweep.run(jobs=1).csv == expected


def test_a_dask_sweep_gives_the_same_csv(failing_spec, tmp_path):
    import distributed
    sweep = ts.Sweep(failing_spec)
    local = sweep.run()
    done, expected = cli_csv(failing_spec, tmp_path / "cli")
    assert done.returncode == 1 and "1 of 40 cases failed" in done.stderr, done.stderr
    assert local.csv == expected
    [failed] = local.failed
    assert failed["index"] == 7 and "max_steps" in failed["status"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            one_each = sweep.run_dask(client)
            batched = sweep.run_dask(client, batch_size=7)
            # A few hundred short cases: the 300-case spec, 10 per task.
            big = ts.Sweep(SPEC_300)
            big_dask = big.run_dask(client, batch_size=10)
    _, expected_300 = cli_csv(SPEC_300, tmp_path / "cli-300")
    assert big_dask.csv == expected_300 and len(big_dask.rows) == 300
    assert one_each.csv == expected
    assert batched.csv == expected
    out = tmp_path / "dask.csv"
    one_each.write(out)
    assert out.read_text() == expected


def test_spec_errors_are_one_line(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text(f'base = "{ROOT / "models" / "paper-single-tether.toml"}"\n[[parameter]]\nkey = "target.mass"\nrange = {{ start = 1.0, stop = 2.0, count = 1 }}\n')
    with pytest.raises(td.ScenarioError) as caught:
        ts.Sweep(spec)
    message = str(caught.value)
    assert "\n" not in message and str(spec) in message and "parameter[0].range.count" in message
    spec.write_text(f'base = "{ROOT / "models" / "paper-single-tether.toml"}"\n[[parameter]]\nkey = "target.mass"\nvalues = [1.0, -2.0]\n')
    with pytest.raises(td.ScenarioError, match="case 1"):
        ts.Sweep(spec)
