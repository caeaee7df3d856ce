//! Mathematical building blocks with no dynamics: Gauss quadrature, rotations, and the small
//! linear-algebra kernels the assembly uses (banded Cholesky, dense in-place solve)
//! and the recorded sparsity pattern ([`sparse::Pattern`]) their sparse entries are written
//! through.

pub mod banded;
pub mod dense;
pub mod gauss;
pub mod rotation;
pub mod sparse;
