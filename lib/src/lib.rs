//! # tether-dae
//!
//! Dynamics of a tethered post-capture system for space-debris removal: a chaser satellite and a
//! tumbling target (3-D rigid bodies) joined by a tether — one tether (harpoon, gripper) or a
//! main tether branching into four sub-tethers (net) — after Shan & Shi, *Comparison of Tethered
//! Post-Capture System Models for Space Debris Removal*, Aerospace 9 (2022) 33.
//!
//! Data flows one way:
//!
//! ```text
//! models/*.toml ─► scenario (serde mirror) ─► Config ─► System (bodies, tether elements, joints)
//!       ─► DAE (residual, sparse Jacobian, mass) ─► integrator (BDF / SDIRK / RK4) ─► Sink ─► Trajectory or CSV, JSON, plots
//!                                   └─► modal analysis (same element mass/stiffness kernels)
//! ```
//!
//! Three tether models share one set of element kernels ([`model`]):
//! the modified dumbbell (a single tension-only spring–damper, paper Eq. 1), the lumped-mass
//! chain (Eq. 5) and the ANCF cable element (Eqs. 6–14). Modal analysis ([`modal`]) assembles its
//! mass and stiffness matrices from the same kernels.

pub mod compare;
pub mod config;
pub mod control;
pub mod dae;
pub mod error;
pub mod events;
pub mod extrema;
pub mod integrate;
pub mod math;
pub mod modal;
pub mod model;
pub mod output;
pub mod scenario;
pub mod signal;
pub mod solve;
pub mod sweep;
pub mod system;
pub mod text;

pub use config::Config;
pub use error::Error;
pub use solve::{
    solve_dae, solve_system, solve_system_controlled, solve_system_into, Solution, SolveError,
};
