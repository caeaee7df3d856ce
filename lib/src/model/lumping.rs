//! Node masses of a lumped-mass chain (paper Section 2.3, Eq. 31).
//!
//! A tether of mass m_t cut into n equal segments has n + 1 nodes. Two conventions
//! ([`Lumping`]):
//!
//! - [`Lumping::Paper`]: every node carries m_t/(n + 1). With the paper's "N mass points" read
//!   as N interior points plus the two end points (n = N + 1 segments), these are the N + 2
//!   equal masses m_t/(N + 2) that reproduce the lumped-mass columns of Tables 4–5 to every
//!   printed digit (validation/NOTES.md, "Lumped-mass convention").
//! - [`Lumping::Uniform`]: each segment's mass m_t/n is split half to each of its nodes: end
//!   nodes m_t/(2n), interior nodes m_t/n (the consistent-with-kinetic-energy lumping).
//!
//! Both sum to m_t. Tip bodies' masses are added to the end nodes by the caller.

use crate::config::Lumping;

/// Node masses (kg) of a chain of `segments` equal segments carrying `total_mass` (kg):
/// `segments + 1` values, see the module documentation.
///
/// # Panics
/// If `segments` is 0 (programmer error: counts are validated in the configuration).
#[track_caller]
pub fn node_masses(total_mass: f64, segments: usize, lumping: Lumping) -> Vec<f64> {
    assert!(
        segments >= 1,
        "node_masses: a chain needs at least one segment"
    );
    let mut out = vec![0.0; segments + 1];
    node_masses_into(total_mass, lumping, &mut out);
    out
}

/// As [`node_masses`], writing into `out`; the number of segments is `out.len() − 1`.
///
/// # Panics
/// If `out.len() < 2`.
#[track_caller]
pub fn node_masses_into(total_mass: f64, lumping: Lumping, out: &mut [f64]) {
    assert!(
        out.len() >= 2,
        "node_masses_into: a chain has at least two nodes, got {}",
        out.len()
    );
    let nodes = out.len();
    let segments = nodes - 1;
    match lumping {
        Lumping::Paper => out.fill(total_mass / nodes as f64),
        Lumping::Uniform => {
            let interior = total_mass / segments as f64;
            out.fill(interior);
            out[0] = 0.5 * interior;
            out[segments] = 0.5 * interior;
        }
    }
}
