"""Parameter sweeps: the ``tether sweep`` spec format (docs/sweeps.md), run here on all
cores or distributed on a Dask cluster, with the same ``sweep.csv``.

A spec is loaded once (:class:`Sweep`); it carries the base scenario's text, and its cases are
self-contained (each holds its full scenario text), so a worker needs the package but none of
the files. Every case is deterministic (random parameters are drawn from the spec's seed on
the client), and the CSV is written from the rows in case order, so a local run, a Dask run
and ``tether sweep`` give byte-identical files::

    import tether_dae.sweep as ts
    sweep = ts.Sweep("sweeps/paper-dumbbell-300.toml")
    local = sweep.run()                       # all cores here (Rust threads)
    from dask.distributed import Client, LocalCluster
    with Client(LocalCluster(n_workers=2, threads_per_worker=1)) as client:
        remote = sweep.run_dask(client)       # the same cases, one Dask task each
    assert local.csv == remote.csv

On a cluster the client comes from ``dask-jobqueue`` (e.g. ``SLURMCluster``), see docs/python.md.

Ctrl-C during :meth:`Sweep.run` starts no new case and stops the running ones at their next
step; the ``KeyboardInterrupt`` is raised with every row in its ``result`` (a
:class:`SweepResult`: the finished cases, the stopped ones ``interrupted by SIGINT``, the rest
``not run: interrupted by SIGINT``), as ``tether sweep`` writes them.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Dict, List, Optional, Union

from . import _integer, _native, _real

__all__ = ["Sweep", "SweepResult", "run_case"]


def run_case(case_json: str, report_times: List[float]) -> str:
    """Runs one case (the JSON of a case) and returns its row as JSON: the task a Dask worker
    runs. Never raises for a failed run (the row's ``status`` says why); ``report_times``
    (s) must be finite and >= 0, as in a spec."""
    if not isinstance(case_json, str):
        raise TypeError(f"case_json = {case_json!r}: must be the JSON text of a case (Sweep.cases)")
    return _native.sweep_run_case(case_json, _report_times(report_times))


def _report_times(times: Any) -> List[float]:
    """``times`` as a list of floats, each finite and >= 0 (s); else a TypeError or ValueError
    naming the entry."""
    if isinstance(times, (str, bytes)) or not hasattr(times, "__iter__"):
        raise TypeError(f"report_times = {times!r}: must be a sequence of times (s)")
    out = []
    for i, t in enumerate(times):
        x = _real(f"report_times[{i}]", t)
        if not (math.isfinite(x) and x >= 0.0):
            raise ValueError(f"report_times[{i}] = {t!r}: must be finite and >= 0 (s)")
        out.append(x)
    return out


class SweepResult:
    """The rows of a sweep (dicts, in case order) and its ``sweep.csv`` text."""

    def __init__(self, spec_json: str, rows_json: List[str]):
        self.csv: str = _native.sweep_csv(spec_json, rows_json)
        self.rows: List[Dict[str, Any]] = sorted((json.loads(r) for r in rows_json), key=lambda r: r["index"])

    @property
    def failed(self) -> List[Dict[str, Any]]:
        """The rows of the cases that did not complete."""
        return [r for r in self.rows if r["status"] != "completed"]

    def write(self, path: Union[str, os.PathLike]) -> None:
        """Writes the CSV to ``path``."""
        with open(path, "w", newline="") as f:
            f.write(self.csv)


class Sweep:
    """A sweep spec file, parsed and checked (one-line :class:`tether_dae.ScenarioError` if
    not), and its cases (validated before anything runs)."""

    def __init__(self, path: Union[str, os.PathLike]):
        self.path = os.fspath(path)
        self.spec_json: str = _native.sweep_spec(self.path)
        spec = json.loads(self.spec_json)
        self.name: str = spec["name"]
        self.report_times: List[float] = spec["report_times"]
        self.cases: List[str] = _native.sweep_cases(self.spec_json)

    def __len__(self) -> int:
        return len(self.cases)

    def run(self, jobs: Optional[int] = None) -> SweepResult:
        """Runs every case here, on ``jobs`` threads (None or 0: all cores, as ``tether sweep
        --jobs``). Ctrl-C raises ``KeyboardInterrupt`` with every row in its ``result``."""
        if jobs is not None:
            jobs = _integer("jobs", jobs, 0)
        rows, interrupt = _native.sweep_run_local(self.cases, self.report_times, jobs)
        result = SweepResult(self.spec_json, rows)
        if interrupt is not None:
            interrupt.result = result
            raise interrupt
        return result

    def run_dask(self, client: Any, batch_size: Optional[int] = None) -> SweepResult:
        """Runs every case as a task on the Dask ``client``'s cluster and gathers the rows.
        ``batch_size`` groups cases per task (default: one each)."""
        times = self.report_times
        if batch_size is not None:
            batch_size = _integer("batch_size", batch_size, 1)
        if batch_size is None or batch_size == 1:
            futures = client.map(run_case, self.cases, report_times=times, pure=False)
            rows = client.gather(futures)
        else:
            batches = [self.cases[i : i + batch_size] for i in range(0, len(self.cases), batch_size)]
            futures = client.map(_run_batch, batches, report_times=times, pure=False)
            rows = [row for batch in client.gather(futures) for row in batch]
        return SweepResult(self.spec_json, rows)

    def __repr__(self) -> str:
        return f"Sweep(name={self.name!r}, cases={len(self)})"


def _run_batch(cases: List[str], report_times: List[float]) -> List[str]:
    return [run_case(c, report_times) for c in cases]
