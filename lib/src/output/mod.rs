//! Output: plots, CSV and JSON writers.

pub mod plot;
pub mod run;
pub mod snapshot;
pub mod state;
pub mod vtk;
