//! diffsol adapter (being written).
use super::{Counters, Observer, SolveOptions, StepFailure};
use crate::config::IntegratorKind;
use crate::dae::TetherDae;

/// Implicit integration with diffsol.
pub fn integrate(_: &TetherDae, m: IntegratorKind, _: &SolveOptions, _: &[f64], _: &mut Observer) -> Result<Counters, (Counters, StepFailure)> {
    Err((Counters::default(), StepFailure { time: 0.0, reason: format!("{} not available yet", m.name()) }))
}
