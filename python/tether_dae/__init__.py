"""tether-dae from Python: tethered post-capture dynamics (Shan & Shi, Aerospace 2022 and beyond).

A scenario is the same TOML the ``tether`` program reads (see docs/scenario-files.md);
it can come from a file, a TOML string or a dict, and any key can be overridden by its dotted
path (``"target.angular_velocity"``, ``"model.kind"``)::

    import tether_dae as td
    sc = td.Scenario.from_file("models/paper-single-tether.toml", {"model.kind": "ancf"})
    run = td.simulate(sc, t_end=2.0)
    run["t"], run["target_w"]          # numpy arrays, one per trajectory.csv column
    run.summary["peak_tension_chaser"] # summary.json as a dict

A controller can be a Python callable: ``td.simulate(sc, controller=f, control_period=0.02)``
calls ``f(m)`` every period with the measurement ``m`` (a numpy array, entries named in
``td.MEASUREMENT_NAMES``: t, tension at the reel, deployed length and rate, chaser–target
distance and rate, the target's ω and angular momentum about its centre of mass, body frame,
then the unit vector from chaser to target, the lever and direction of the tether's pull on
the target, target body frame, and the tether's span and its rate) and holds what it returns
until the next call: the reel's rate (m/s: a float or a one-element array), or a dict of any
of ``reel_rate`` (m/s), ``chaser_force`` (N, system frame), ``chaser_torque`` (N·m, the
chaser's body frame) and ``commanded_tension`` (N).

Every value is validated exactly as the ``tether`` program validates it, and errors are the
same one-line messages: :class:`ScenarioError` (a ``ValueError``) for the scenario,
:class:`SolveError` (a ``RuntimeError``) for a run that fails; a run that fails while
integrating keeps what it computed in the exception's ``run``. Solves release the GIL (runs in
threads proceed in parallel) and stop at Ctrl-C (also while a Python controller runs): the
``KeyboardInterrupt`` is raised with the samples computed so far in its ``run`` (status
``interrupted``). An argument of the wrong type is a ``TypeError`` and a value out of range a
``ValueError``, each naming the argument.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np

from . import _native
from ._native import MEASUREMENT_NAMES, ScenarioError, SolveError

__all__ = [
    "Scenario",
    "Run",
    "simulate",
    "modes",
    "MEASUREMENT_NAMES",
    "toml_literal",
    "ScenarioError",
    "SolveError",
]


def toml_literal(value: Any) -> str:
    """The TOML literal of a Python value: bool, int, float (inf and nan too), str, a sequence
    (list, tuple, numpy array) of such values, or a mapping (an inline table)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(value, str):
        # A JSON string is a TOML basic string (same escapes).
        return json.dumps(value)
    if isinstance(value, np.ndarray):
        return toml_literal(value.tolist())
    if isinstance(value, Mapping):
        items = ", ".join(f"{json.dumps(str(k))} = {toml_literal(v)}" for k, v in value.items())
        return "{" + items + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise TypeError(f"no TOML value for {value!r} of type {type(value).__name__}")


def _keys(values: Optional[Mapping[str, Any]], prefix: str = "") -> List[Tuple[str, str]]:
    """(dotted key, TOML literal) pairs of a mapping; nested mappings extend the key, except
    inside arrays (arrays of tables stay values)."""
    pairs: List[Tuple[str, str]] = []
    for key, value in (values or {}).items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            pairs.extend(_keys(value, path + "."))
        else:
            pairs.append((path, toml_literal(value)))
    return pairs


class Scenario:
    """A validated scenario: its TOML text (with every override written in) and its origin
    (the file it came from, which names it and appears in messages)."""

    def __init__(self, text: str, origin: str = "<string>", overrides: Optional[Mapping[str, Any]] = None):
        self.origin = str(origin)
        self.text = _native.set_keys(text, self.origin, _keys(overrides))
        self.name = _native.validate(self.text, self.origin)

    @classmethod
    def from_file(cls, path: Union[str, os.PathLike], overrides: Optional[Mapping[str, Any]] = None) -> "Scenario":
        """The scenario in file ``path``, with ``overrides`` (dotted key → value)."""
        path = os.fspath(path)
        return cls(_native.read_scenario(path), path, overrides)

    @classmethod
    def from_toml(cls, text: str, overrides: Optional[Mapping[str, Any]] = None, origin: str = "<string>") -> "Scenario":
        """The scenario in TOML ``text``."""
        return cls(text, origin, overrides)

    @classmethod
    def from_dict(cls, tables: Mapping[str, Any], overrides: Optional[Mapping[str, Any]] = None, origin: str = "<dict>") -> "Scenario":
        """The scenario whose tables are ``tables`` (``{"chaser": {"mass": 10.0, ...}, ...}``,
        as the TOML file would read)."""
        return cls(_native.set_keys("", origin, _keys(tables)), origin, overrides)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A copy with ``overrides`` (dotted key → value) written in."""
        return Scenario(self.text, self.origin, overrides)

    def __repr__(self) -> str:
        return f"Scenario(name={self.name!r}, origin={self.origin!r})"


def _integer(name: str, value: Any, least: int) -> int:
    """``value`` as an int, if it is an integer (not a bool) >= ``least``; else a TypeError or
    ValueError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} = {value!r}: must be an integer >= {least}")
    if value < least:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {least}")
    return int(value)


def _real(name: str, value: Any) -> float:
    """``value`` as a float, if it is a real number (not a bool); else a TypeError naming
    ``name`` (its range is checked where it is used)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} = {value!r}: must be a number")
    return float(value)


class Run:
    """A simulation's output: one numpy array per ``trajectory.csv`` column (``run["t"]``,
    ``run.columns``), the summary (``summary.json`` as a dict), the status (``completed``,
    ``failed`` or ``interrupted``) and the failure's or interruption's one-line message
    (``error``)."""

    def __init__(self, result: Dict[str, Any]):
        self.columns: Dict[str, np.ndarray] = {name: result["data"][name] for name in result["columns"]}
        self.summary: Dict[str, Any] = json.loads(result["summary"])
        self.status: str = result["status"]
        self.error: Optional[str] = result["error"]
        self.updates: int = result.get("updates", 0)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(self.columns["t"])

    @property
    def t(self) -> np.ndarray:
        """Sample times, s."""
        return self.columns["t"]

    def __repr__(self) -> str:
        return f"Run(status={self.status!r}, samples={len(self)}, scenario={self.summary.get('scenario')!r})"


ScenarioLike = Union[Scenario, str, os.PathLike]


def _scenario(scenario: ScenarioLike, overrides: Mapping[str, Any]) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario.with_overrides(overrides) if overrides else scenario
    return Scenario.from_file(scenario, overrides)


def simulate(
    scenario: ScenarioLike,
    overrides: Optional[Mapping[str, Any]] = None,
    *,
    model: Optional[str] = None,
    integrator: Optional[str] = None,
    t_end: Optional[float] = None,
    rtol: Optional[float] = None,
    controller: Optional[Any] = None,
    control_period: Optional[float] = None,
) -> Run:
    """Simulates ``scenario`` (a :class:`Scenario` or a file path) with ``overrides``; the
    keywords are shorthands for ``model.kind``, ``solver.integrator``, ``solver.t_end`` and
    ``solver.rtol``. With ``controller`` (a callable, see the module documentation) and
    ``control_period`` (s) the callable drives the scenario's ``[reel]`` (a rate needs one
    without ``[[reel.payout]]``) and the chaser's thrust and torque, the scenario having no
    ``[control]`` of its own; ``run.updates`` counts its calls.
    Raises :class:`SolveError` if the run fails, a controller that raises or returns no finite
    rate included (its ``run`` attribute holds the samples computed up to the failure); Ctrl-C
    (or a controller raising ``KeyboardInterrupt`` or ``SystemExit``) raises that exception,
    with the samples so far in its ``run``."""
    keys: Dict[str, Any] = dict(overrides or {})
    for key, value in (("model.kind", model), ("solver.integrator", integrator), ("solver.t_end", t_end), ("solver.rtol", rtol)):
        if value is not None:
            keys[key] = value
    sc = _scenario(scenario, keys)
    if controller is not None and not callable(controller):
        raise TypeError(f"controller = {controller!r}: must be a callable (numpy array -> rate or dict of commands)")
    if control_period is not None:
        if controller is None:
            raise ValueError(f"control_period = {control_period!r} without a controller: give controller= too")
        control_period = _real("control_period", control_period)
    result = _native.simulate(sc.text, sc.origin, controller, control_period)
    run = Run(result)
    interrupt = result["interrupt"]
    if interrupt is not None:
        interrupt.run = run
        raise interrupt
    if run.status != "completed":
        error = SolveError(run.error or run.status)
        error.run = run
        raise error
    return run


def modes(scenario: ScenarioLike, count: int = 5, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """The first ``count`` axial natural frequencies, Hz, of the main tether alone and of the
    tethered system by every model (the paper's Tables 4–5), as ``tether modes --json``."""
    count = _integer("count", count, 1)
    sc = _scenario(scenario, dict(overrides or {}))
    return json.loads(_native.modes(sc.text, sc.origin, count))
