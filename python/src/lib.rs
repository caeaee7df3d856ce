//! `tether_dae._native`: the Rust side of the Python package `tether_dae`.
//!
//! A thin layer over the library, in the terms of its scenario text: every function takes the
//! scenario as TOML text and the path it came from (`origin`, used in messages and to name the
//! scenario), validates it exactly as `tether` does, and raises the library's one-line errors
//! as `ScenarioError` (a `ValueError`) or `SolveError` (a `RuntimeError`). Solves release the
//! GIL; Ctrl-C stops a solve at its next step (the signal is checked every
//! [`SIGNAL_CHECK_STEPS`] steps, and inside a Python controller's call) and a local sweep
//! within [`SIGNAL_POLL`]; what was computed is returned with the `KeyboardInterrupt`, which
//! the Python wrapper (`python/tether_dae/__init__.py`) raises with it attached, as it builds
//! the user-facing objects from what these return.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Duration;

use numpy::PyArray1;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tether_dae::control::{Command, Controller, Measurement};
use tether_dae::integrate::SolveOptions;
use tether_dae::output::run::{columns, row_values, summary_json, RunStatus};
use tether_dae::signal::Interrupt;
use tether_dae::solve::{End, Record, Sink};
use tether_dae::sweep::{self, SweepCase, SweepRow, SweepSpec};
use tether_dae::system::System;
use tether_dae::text::one_line;
use tether_dae::{
    modal, scenario, solve_system_controlled, solve_system_into, Config, Error,
    SolveError as RunError,
};

create_exception!(
    _native,
    ScenarioError,
    PyValueError,
    "A scenario that cannot be read, parsed or validated (one line: file, field, reason)."
);
create_exception!(
    _native,
    SolveError,
    PyRuntimeError,
    "A run that cannot be assembled or whose integration failed (one line: when and why)."
);

/// Ctrl-C is looked for every this many accepted steps.
const SIGNAL_CHECK_STEPS: usize = 64;

/// A local sweep looks for Ctrl-C this often.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// A library error as the Python exception of its kind, with its one-line message.
fn raise(e: Error) -> PyErr {
    let message = one_line(&e.to_string());
    match e {
        Error::Scenario(_) | Error::Sweep(_) | Error::Usage { .. } | Error::InitialState { .. } => {
            ScenarioError::new_err(message)
        }
        _ => SolveError::new_err(message),
    }
}

/// The validated configuration of scenario `text`.
fn config(text: &str, origin: &str) -> PyResult<Config> {
    scenario::parse(text, Path::new(origin)).map_err(|e| raise(e.into()))
}

/// Reads a scenario file's text (a missing or unreadable file is a `ScenarioError`).
#[pyfunction]
fn read_scenario(path: &str) -> PyResult<String> {
    std::fs::read_to_string(path).map_err(|source| {
        raise(Error::Scenario(scenario::ScenarioError::Read {
            path: path.into(),
            source,
        }))
    })
}

/// Writes `keys` ((dotted key, TOML literal) pairs) into `text` (`scenario::set_keys`),
/// without validating the result.
#[pyfunction]
fn set_keys(text: &str, origin: &str, keys: Vec<(String, String)>) -> PyResult<String> {
    scenario::set_keys(text, Path::new(origin), &keys).map_err(|e| raise(e.into()))
}

/// Validates scenario `text` and returns the scenario's name.
#[pyfunction]
fn validate(text: &str, origin: &str) -> PyResult<String> {
    Ok(config(text, origin)?.name.clone())
}

/// The output samples of a run, column by column.
struct Columns<'a> {
    py_signal: &'a mut Option<PyErr>,
    data: Vec<Vec<f64>>,
    row: Vec<f64>,
    steps: usize,
}

impl Sink for Columns<'_> {
    fn sample(&mut self, record: &Record, _q: &[f64], _v: &[f64]) -> ControlFlow<()> {
        row_values(record, &mut self.row);
        for (column, x) in self.data.iter_mut().zip(&self.row) {
            column.push(*x);
        }
        ControlFlow::Continue(())
    }

    fn step(&mut self, _t: f64) -> ControlFlow<()> {
        self.steps += 1;
        if self.steps.is_multiple_of(SIGNAL_CHECK_STEPS) {
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                *self.py_signal = Some(e);
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    }
}

/// A Python callable as a [`Controller`]: called every `period` s with the measurement as a
/// numpy array [`MEASUREMENT_NAMES`], it returns its commands, held until its next call: the
/// reel's pay-out rate (m/s) as a float or a one-element array, or a dict of any of
/// `reel_rate` (m/s), `chaser_force` (three numbers, N, system frame: a force on the chaser's
/// centre of mass), `chaser_torque` (three numbers, N·m, the chaser's body frame) and
/// `commanded_tension` (N, recorded beside the tension), the same channels
/// as a Rust [`Command`]. An exception, a value of another shape or a number that is not
/// finite fails the run at that update with one line naming the call; a `KeyboardInterrupt`
/// (Ctrl-C while Python code runs lands in the callable) or `SystemExit` stops it too, and is
/// kept in `interrupt` to be raised again.
struct PyController {
    callable: Py<PyAny>,
    period: f64,
    calls: usize,
    interrupt: Option<PyErr>,
}

/// The measurement array's entries, in order.
/// The entries, in order, of [`Measurement`]'s fields: `direction_*` the unit vector from the
/// chaser's centre of mass to the target's (system frame), `target_lever_*` the lever of the
/// tether's pull on the target and `tether_direction_*` its direction (target body frame),
/// `span` the straight distance between the tether's ends and `span_rate` its rate.
const MEASUREMENT_NAMES: [&str; 23] = [
    "t",
    "tension",
    "deployed_length",
    "reel_rate",
    "distance",
    "distance_rate",
    "target_wx",
    "target_wy",
    "target_wz",
    "target_hx",
    "target_hy",
    "target_hz",
    "direction_x",
    "direction_y",
    "direction_z",
    "target_lever_x",
    "target_lever_y",
    "target_lever_z",
    "tether_direction_x",
    "tether_direction_y",
    "tether_direction_z",
    "span",
    "span_rate",
];

/// The measurement as the array [`MEASUREMENT_NAMES`] names.
fn measurement_values(m: &Measurement) -> Vec<f64> {
    let mut values = vec![
        m.t,
        m.tension,
        m.deployed_length,
        m.reel_rate,
        m.distance,
        m.distance_rate,
    ];
    for v in [
        m.target_omega,
        m.target_angular_momentum,
        m.direction,
        m.target_lever,
        m.tether_direction,
    ] {
        values.extend(v.iter());
    }
    values.extend([m.span, m.span_rate]);
    debug_assert_eq!(values.len(), MEASUREMENT_NAMES.len());
    values
}

/// The commands a Python controller returned (see [`PyController`]).
fn command_of(out: &Bound<'_, PyAny>) -> Result<Command, String> {
    let number = |value: &Bound<'_, PyAny>, what: &str| -> Result<f64, String> {
        if let Ok(x) = value.extract::<f64>() {
            return Ok(x);
        }
        match value.extract::<Vec<f64>>() {
            Ok(v) => match v[..] {
                [x] => Ok(x),
                _ => Err(format!(
                    "its call returned {} numbers, not one ({what})",
                    v.len()
                )),
            },
            Err(_) => Err(format!(
                "its call returned {}, not a float or a one-element array ({what})",
                value.repr().map_or("a value".into(), |r| r.to_string())
            )),
        }
    };
    let vector = |value: &Bound<'_, PyAny>, what: &str| -> Result<nalgebra::Vector3<f64>, String> {
        let v: Vec<f64> = value.extract().map_err(|_| {
            format!(
                "its call returned {} for {what}, not three numbers",
                value.repr().map_or("a value".into(), |r| r.to_string())
            )
        })?;
        match v[..] {
            [x, y, z] => Ok(nalgebra::Vector3::new(x, y, z)),
            _ => Err(format!(
                "its call returned {} numbers for {what}, not three",
                v.len()
            )),
        }
    };
    let Ok(dict) = out.cast::<PyDict>() else {
        let rate = number(out, "the reel's rate, m/s; or a dict of commands: reel_rate, chaser_force, chaser_torque, commanded_tension")?;
        return Ok(Command {
            reel_rate: Some(rate),
            ..Command::default()
        });
    };
    let mut command = Command::default();
    for (key, value) in dict.iter() {
        let key: String = key
            .extract()
            .map_err(|_| format!("its call returned a dict with the key {}: keys are reel_rate, chaser_force, chaser_torque, commanded_tension", key.repr().map_or("?".into(), |r| r.to_string())))?;
        match key.as_str() {
            "reel_rate" => command.reel_rate = Some(number(&value, "reel_rate, m/s")?),
            "commanded_tension" => {
                let tension = number(&value, "commanded_tension, N")?;
                if !tension.is_finite() {
                    return Err(format!("its call returned commanded_tension = {tension}, not a finite number (N)"));
                }
                command.commanded_tension = Some(tension);
            }
            "chaser_force" => command.chaser_force = Some(vector(&value, "chaser_force (N, system frame)")?),
            "chaser_torque" => command.chaser_torque = Some(vector(&value, "chaser_torque (N·m, the chaser's body frame)")?),
            other => {
                return Err(format!(
                    "its call returned a dict with the key {other:?}: keys are reel_rate, chaser_force, chaser_torque, commanded_tension"
                ))
            }
        }
    }
    Ok(command)
}

impl Controller for PyController {
    fn name(&self) -> String {
        "the Python controller".into()
    }

    fn period(&self) -> f64 {
        self.period
    }

    fn update(&mut self, m: &Measurement) -> Result<Command, String> {
        self.calls += 1;
        let values = measurement_values(m);
        Python::attach(|py| {
            let array = PyArray1::from_vec(py, values);
            let out = self.callable.call1(py, (array,)).map_err(|e| {
                let message = one_line(&format!("its call raised {e}"));
                if !e.is_instance_of::<PyException>(py) {
                    self.interrupt = Some(e);
                }
                message
            })?;
            command_of(out.bind(py))
        })
    }
}

/// Simulates the scenario: a dict with `columns` (the trajectory's column names, in the order
/// of `trajectory.csv`), `data` (name → numpy array), `summary` (the text of `summary.json`),
/// `status` (`completed` | `failed`) and `error` (the failure's one line, or None). A run
/// that fails while integrating returns what it computed up to then, with its status; one
/// that cannot start raises.
///
/// With `controller` (a Python callable, see [`PyController`]) and `period` (s), the callable
/// drives the reel (the scenario needs a `[reel]` without `[[reel.payout]]` and without
/// `[control]`); `updates` in the result counts its calls.
#[pyfunction]
#[pyo3(signature = (text, origin, controller=None, period=None))]
fn simulate<'py>(
    py: Python<'py>,
    text: &str,
    origin: &str,
    controller: Option<Py<PyAny>>,
    period: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let config = config(text, origin)?;
    let system = System::new(&config).map_err(|e| raise(Error::Solve(RunError::from(e))))?;
    let mut controller = match (controller, period) {
        (None, _) => None,
        (Some(callable), Some(period)) if period > 0.0 && period.is_finite() => {
            let origin_name = origin.to_string();
            // A reel rate commanded without a [reel], or beside its schedules, fails the run at
            // that update (the library's check): a controller may command the thrust alone.
            if system.control.is_some() {
                return Err(ScenarioError::new_err(format!(
                    "{origin_name}: the scenario has a [control] table of its own"
                )));
            }
            Some(PyController {
                callable,
                period,
                calls: 0,
                interrupt: None,
            })
        }
        (Some(_), None) => {
            return Err(PyValueError::new_err(
                "a controller needs control_period: give a period in s, > 0 and finite",
            ))
        }
        (Some(_), Some(p)) => {
            return Err(PyValueError::new_err(format!(
                "control_period = {p}: give a period in s, > 0 and finite"
            )))
        }
    };
    let names = columns(system.sub_tensions.len());
    let options = SolveOptions::from_config(&config);
    let mut signal = None;
    let (outcome, data) = py.detach(|| {
        let mut sink = Columns {
            py_signal: &mut signal,
            data: vec![Vec::new(); names.len()],
            row: Vec::new(),
            steps: 0,
        };
        let outcome = match controller.as_mut() {
            Some(c) => solve_system_controlled(system, &options, &mut sink, Some(c)),
            None => solve_system_into(system, &options, &mut sink),
        };
        (outcome, sink.data)
    });
    // Ctrl-C, seen by the sink or raised inside the controller's call.
    let interrupt = signal.or_else(|| controller.as_mut().and_then(|c| c.interrupt.take()));
    let status = match &interrupt {
        Some(e) => RunStatus::Interrupted(e.get_type(py).name()?.to_string()),
        None => RunStatus::of(&outcome.end, None),
    };
    let result = PyDict::new(py);
    let arrays = PyDict::new(py);
    for (name, column) in names.iter().zip(data) {
        arrays.set_item(name, PyArray1::from_vec(py, column))?;
    }
    result.set_item("columns", names)?;
    result.set_item("updates", controller.as_ref().map_or(0, |c| c.calls))?;
    result.set_item("data", arrays)?;
    result.set_item("summary", summary_json(&config.name, &outcome, &status))?;
    result.set_item("status", status.name())?;
    result.set_item(
        "error",
        match (&status, &outcome.end) {
            (RunStatus::Interrupted(name), _) => Some(format!(
                "interrupted by {name} at t = {:.6} s",
                outcome.statistics.t_reached
            )),
            (_, End::Failed(f)) => Some(one_line(&f.to_string())),
            _ => None,
        },
    )?;
    result.set_item("interrupt", interrupt.map(|e| e.into_value(py)))?;
    Ok(result)
}

/// The first `count` axial natural frequencies of the main tether alone and of the tethered
/// system by every model, as the JSON text `tether modes --json` prints.
#[pyfunction]
fn modes(py: Python<'_>, text: &str, origin: &str, count: usize) -> PyResult<String> {
    let config = config(text, origin)?;
    let report = py.detach(|| modal::modes(&config, count)).map_err(raise)?;
    serde_json::to_string(&report).map_err(|e| SolveError::new_err(e.to_string()))
}

/// A sweep spec file, parsed and checked (`tether_dae::sweep::SweepSpec`), as JSON: it holds
/// the base scenario's text, so it travels to workers without the files.
#[pyfunction]
fn sweep_spec(path: &str) -> PyResult<String> {
    let spec = SweepSpec::load(Path::new(path)).map_err(|e| raise(e.into()))?;
    Ok(serde_json::to_string(&spec).expect("a spec serialises"))
}

fn spec_of(spec_json: &str) -> PyResult<SweepSpec> {
    serde_json::from_str(spec_json)
        .map_err(|e| ScenarioError::new_err(format!("not a sweep spec: {e}")))
}

/// The spec's cases, each as the JSON of a self-contained `SweepCase`; every case's scenario
/// is validated first (an invalid one raises `ScenarioError` naming the case and key).
#[pyfunction]
fn sweep_cases(spec_json: &str) -> PyResult<Vec<String>> {
    let cases = spec_of(spec_json)?.cases().map_err(|e| raise(e.into()))?;
    Ok(cases
        .iter()
        .map(|c| serde_json::to_string(c).expect("a case serialises"))
        .collect())
}

/// A `SweepCase` from its JSON.
fn case_of(case_json: &str) -> PyResult<SweepCase> {
    serde_json::from_str(case_json)
        .map_err(|e| ScenarioError::new_err(format!("not a sweep case: {e}")))
}

/// Runs one case (JSON of a `SweepCase`) and returns its row as JSON; never raises for a
/// failed run (the row's status says why). Releases the GIL.
#[pyfunction]
fn sweep_run_case(py: Python<'_>, case_json: &str, report_times: Vec<f64>) -> PyResult<String> {
    let case = case_of(case_json)?;
    let row = py.detach(|| sweep::run_case(&case, &report_times));
    Ok(serde_json::to_string(&row).expect("a row serialises"))
}

/// Runs the cases (JSON of `SweepCase`s, as `sweep_cases` gives them: expanded and validated
/// once) on `jobs` threads here (None: all cores); the rows as JSON, in case order, and the
/// `KeyboardInterrupt` that stopped the sweep, if one did (Ctrl-C, looked for every
/// [`SIGNAL_POLL`]: no case starts after it, the running ones stop at their next step, and
/// every case has its row, `interrupted by SIGINT` or `not run: interrupted by SIGINT`).
/// Releases the GIL.
#[pyfunction]
#[pyo3(signature = (cases_json, report_times, jobs=None))]
fn sweep_run_local(
    py: Python<'_>,
    cases_json: Vec<String>,
    report_times: Vec<f64>,
    jobs: Option<usize>,
) -> PyResult<(Vec<String>, Option<Py<PyAny>>)> {
    let cases = cases_json
        .iter()
        .map(|c| case_of(c))
        .collect::<PyResult<Vec<_>>>()?;
    let interrupt = Interrupt::default();
    let mut raised = None;
    let rows = py.detach(|| {
        std::thread::scope(|s| {
            let sweep =
                s.spawn(|| sweep::run_cases(&cases, &report_times, jobs, false, None, &interrupt));
            while !sweep.is_finished() {
                std::thread::sleep(SIGNAL_POLL);
                if raised.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        raised = Some(e);
                        interrupt.set_sigint();
                    }
                }
            }
            sweep
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        })
    });
    let rows = rows.map_err(|e| raise(e.into()))?;
    Ok((
        rows.iter()
            .map(|r| serde_json::to_string(r).expect("a row serialises"))
            .collect(),
        raised.map(|e| e.into_value(py).into_any()),
    ))
}

/// The sweep's `sweep.csv` text from its rows (JSON, any order: they are sorted by case).
#[pyfunction]
fn sweep_csv(spec_json: &str, rows_json: Vec<String>) -> PyResult<String> {
    let spec = spec_of(spec_json)?;
    let mut rows = rows_json
        .iter()
        .map(|r| serde_json::from_str::<SweepRow>(r))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ScenarioError::new_err(format!("not a sweep row: {e}")))?;
    rows.sort_by_key(|r| r.index);
    Ok(sweep::csv(&spec, &rows))
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add("SolveError", m.py().get_type::<SolveError>())?;
    m.add("MEASUREMENT_NAMES", MEASUREMENT_NAMES.to_vec())?;
    m.add_function(wrap_pyfunction!(read_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(set_keys, m)?)?;
    m.add_function(wrap_pyfunction!(validate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(modes, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_spec, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_cases, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_run_case, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_run_local, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_csv, m)?)?;
    Ok(())
}
