//! Mathematical building blocks with no dynamics: Gauss quadrature, rotations.

pub mod gauss;
pub mod rotation;
