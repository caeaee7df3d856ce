//! Tether element kernels: physics only, shared by dynamics and modal analysis.
//!
//! - [`spring`]: the tension-only Kelvin–Voigt spring–damper, the whole tether of the modified
//!   dumbbell (paper Eq. 1) and each segment of the lumped-mass chain (Eq. 5).
//! - [`lumping`]: node masses of the lumped-mass chain (Eq. 31 and the paper's convention that
//!   reproduces Tables 4–5).
//! - [`ancf`]: the ANCF cable element (Eqs. 6–14): consistent mass, internal force, tangent
//!   stiffness and damping.
//! - [`orbit`]: the field of a circular reference orbit in its rotating Hill frame (exact
//!   differential gravity or Clohessy–Wiltshire, centrifugal, Coriolis, gravity-gradient torque).
//!
//! All kernels take and return fixed-size nalgebra types and never allocate; they know nothing
//! of the system assembly or the integrators.

pub mod ancf;
pub mod lumping;
pub mod orbit;
pub mod spring;

pub use ancf::{AncfCable, AncfEval, ElementMatrix, ElementVector};
pub use lumping::{node_masses, node_masses_into};
pub use spring::{SpringDamper, SpringState};
