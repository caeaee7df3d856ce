//! Mathematical building blocks with no dynamics: Gauss quadrature, rotations, and the small
//! linear-algebra kernels the assembly uses (banded Cholesky, dense in-place solve).

pub mod banded;
pub mod dense;
pub mod gauss;
pub mod rotation;
