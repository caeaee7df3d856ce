//! What the programs `tether` (its `simulate`) and `compare-integrators` share: the command-line
//! flags of the solver settings a user sets per run. Each becomes a scenario [`Overrides`] field
//! of the library, validated like the file value it replaces; the library itself knows nothing
//! of the command line.

use tether_dae::scenario::Overrides;

/// Solver flags: absolute tolerances, the error norm and BDF's maximum order.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SolverFlags {
    /// Absolute position tolerance, m (overrides solver.atol_position; compare-integrators
    /// scales it with rtol / the scenario's rtol).
    #[arg(long, value_name = "M", value_parser = crate::number)]
    pub atol_position: Option<f64>,
    /// Absolute velocity tolerance, m/s (overrides solver.atol_velocity; scaled like
    /// --atol-position).
    #[arg(long, value_name = "M_PER_S", value_parser = crate::number)]
    pub atol_velocity: Option<f64>,
    /// BDF: largest order, 1–5 (overrides solver.max_order).
    #[arg(long, value_name = "K")]
    pub max_order: Option<usize>,
    /// Error norm of the implicit methods and dopri5: state or motion (overrides solver.norm).
    #[arg(long, value_name = "NORM")]
    pub norm: Option<String>,
}

impl SolverFlags {
    /// `base` with these flags' overrides set.
    pub fn overrides(&self, base: Overrides) -> Overrides {
        Overrides {
            atol_position: self.atol_position,
            atol_velocity: self.atol_velocity,
            max_order: self.max_order,
            norm: self.norm.clone(),
            ..base
        }
    }
}

/// Parses a number flag, refusing a literal a double cannot hold (`--rtol 1e-400` would
/// otherwise reach the checks as 0 and be reported as "= 0"): clap's `value_parser` for every
/// real-valued flag.
pub fn number(literal: &str) -> Result<f64, String> {
    if let Some(why) = tether_dae::text::unrepresentable_number(literal) {
        return Err(format!("{literal} is {why}"));
    }
    literal
        .parse()
        .map_err(|e: std::num::ParseFloatError| format!("{literal}: {e}"))
}
