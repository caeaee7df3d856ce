//! Axial mass and stiffness matrices of the three discrete tether models (paper Sections
//! 3.2–3.4), assembled from the same element kernels the dynamics uses ([`crate::model`]).
//!
//! All models place the tether along x from the chaser (x = 0) to the target (x = L) and keep
//! only axial displacements. [`TipMasses`] optionally adds the two bodies as point masses at the
//! ends (the "tethered system" of Tables 5 and Figs. 16b–17b).
//!
//! # Modified dumbbell (Eqs. 28–30)
//!
//! ```text
//! M = diag(m₁, m₂),   K = k [[1, −1], [−1, 1]],   k = EA/L,
//! ```
//!
//! with m₁ = m_S, m₂ = m_T for the system and m₁ = m₂ = m_t/2 for the tether alone. Its only
//! elastic mode is ω² = k(1/m₁ + 1/m₂). The dynamics' single-tether dumbbell carries both,
//! m_S + m_t/2 and m_T + m_t/2 ([`crate::system`], *Tether mass at the attachments*); the
//! system model here keeps the paper's Eq. 30 (bodies only), which Table 5 prints.
//!
//! # Lumped mass (Eq. 31)
//!
//! N interior points, N + 1 equal segments of stiffness k = EA/(L/(N + 1))
//! ([`SpringDamper::from_material`]), N + 2 nodes with the masses of
//! [`node_masses`] under the configured [`Lumping`] (validation/NOTES.md, "Lumped-mass convention": [`Lumping::Paper`], N + 2 equal
//! masses m_t/(N + 2), reproduces Tables 4–5; the paper's own text, m_i = m_t/N with k = NEA/L,
//! does not). K is the tridiagonal chain matrix of Eq. (31); with the bodies, m_S and m_T are
//! **added** to the two end nodes (same section), the masses the dynamics' bodies carry.
//!
//! # ANCF cable (Eqs. 32–37)
//!
//! n elements of length L/n, straight and unstretched along x ([`AncfCable::straight`]). Each
//! element's constant mass matrix (Eq. 10) and tangent stiffness K = ∂f/∂e at ė = 0
//! ([`AncfCable::evaluate`]; at zero strain this is Eq. (36), the second term of Eq. (33)
//! vanishing) are assembled over the 6(n + 1) nodal coordinates [r, rₓ] of the nodes. At the
//! straight unstressed state the axial coordinates (the x-components of position and slope,
//! indices 0 and 3 of each node) decouple from the transverse ones: the axial strain's gradient
//! rₓᵀ S′ has only x-components, and the bending energy is quadratic in rₓ × rₓₓ, which axial
//! perturbations keep at zero. [`AncfAssembly::axial_coupling`] measures the coupling blocks so
//! that tests can verify it; only the 2(n + 1) axial rows and columns are kept, so bending modes
//! cannot enter the axial spectrum. [`ancf`] extracts the axial rows and columns element by
//! element (checking each element's coupling blocks) so that it never forms the 3-D matrices.
//! With the bodies, m_S and m_T are added to the axial position mass of the first and last node
//! (Eq. 37, M_n = M + M_r).
//!
//! # Rigid-body mode and size limit
//!
//! Every model is free at both ends, so it has exactly one rigid-body mode, uniform axial
//! translation: all nodal displacements 1 (ANCF: positions 1, slopes 0). [`AxialModel`] carries
//! it so that the eigensolver can remove it exactly ([`crate::modal::eigen`]). The eigensolver is
//! dense (O(n³) time, O(n²) memory); models with more than [`MAX_DOF`] axial coordinates are
//! refused with [`Error::Modal`] before anything is allocated.

use nalgebra::{DMatrix, DVector, Vector3};

use crate::config::{Lumping, TetherConfig};
use crate::model::ancf::{AncfCable, AncfEval, ElementMatrix, ElementVector};
use crate::model::lumping::node_masses;
use crate::model::spring::SpringDamper;
use crate::Error;

/// The element of length `l` whose tangent the modal analysis uses: the taut tether's. At the
/// unstretched state a tension-only cable sits on its switch; the linearisation is that of the
/// taut side, i.e. of the same cable carrying compression (both strain measures also have the
/// same tangent there, EA a aᵀ with |a| = 1).
fn taut_cable(tether: &TetherConfig, l: f64) -> AncfCable {
    AncfCable {
        tension_only: false,
        ..AncfCable::from_material(&tether.material, l)
    }
}

/// Largest number of axial coordinates of a discrete model: 1500 lumped-mass nodes
/// (N ≤ 1498 interior points) or 749 ANCF elements. The dense eigensolver takes about 5 s per
/// problem at this size on one core (`tether modes` solves two); the paper's models have 102
/// and 16 coordinates.
pub const MAX_DOF: usize = 1500;

/// Relative size, against the element's largest entry, above which an axial–transverse entry of
/// an ANCF element matrix counts as coupling (round-off is ~1e-16).
pub const AXIAL_COUPLING_TOLERANCE: f64 = 1e-12;

/// The two bodies as axial point masses at the tether ends, kg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipMasses {
    /// Chaser (service satellite) mass m_S at x = 0, kg.
    pub chaser: f64,
    /// Target mass m_T at x = L, kg.
    pub target: f64,
}

/// An axial eigenproblem K φ = ω² M φ (N/m and kg; N and kg·m² in ANCF slope coordinates)
/// with its rigid-body mode.
#[derive(Debug, Clone, PartialEq)]
pub struct AxialModel {
    /// Stiffness matrix K (symmetric positive semi-definite).
    pub stiffness: DMatrix<f64>,
    /// Mass matrix M (symmetric positive definite).
    pub mass: DMatrix<f64>,
    /// The rigid-body mode r (uniform translation), K r = 0.
    pub rigid_mode: DVector<f64>,
}

/// Refuses a model of `dofs` axial coordinates larger than [`MAX_DOF`].
fn check_size(what: &str, count: usize, dofs: usize) -> Result<(), Error> {
    if dofs > MAX_DOF {
        return Err(Error::Modal {
            reason: format!(
                "{what} {count} give {dofs} axial coordinates, more than the dense \
                 eigensolver's limit of {MAX_DOF}"
            ),
        });
    }
    Ok(())
}

/// The modified dumbbell (Eqs. 28–30): two masses joined by k = EA/L.
pub fn dumbbell(tether: &TetherConfig, tips: Option<TipMasses>) -> AxialModel {
    let k = SpringDamper::from_material(&tether.material, tether.length).stiffness;
    let (m1, m2) = match tips {
        Some(t) => (t.chaser, t.target),
        None => {
            let half = 0.5 * tether.material.mass_per_length() * tether.length;
            (half, half)
        }
    };
    AxialModel {
        stiffness: chain_stiffness(k, 2),
        mass: DMatrix::from_diagonal(&DVector::from_vec(vec![m1, m2])),
        rigid_mode: DVector::from_element(2, 1.0),
    }
}

/// The lumped-mass chain (Eq. 31) with `interior_points` = N ≥ 1 interior points: N + 2 nodes,
/// N + 1 springs of stiffness EA(N + 1)/L.
///
/// # Errors
/// [`Error::Modal`] if N is 0 or N + 2 exceeds [`MAX_DOF`].
pub fn lumped_mass(
    tether: &TetherConfig,
    interior_points: usize,
    lumping: Lumping,
    tips: Option<TipMasses>,
) -> Result<AxialModel, Error> {
    if interior_points == 0 {
        return Err(Error::Modal {
            reason: "a lumped-mass chain needs at least one interior point".into(),
        });
    }
    check_size(
        "lumped points",
        interior_points,
        interior_points.saturating_add(2),
    )?;
    let segments = interior_points + 1;
    let k =
        SpringDamper::from_material(&tether.material, tether.length / segments as f64).stiffness;
    let mut masses = node_masses(
        tether.material.mass_per_length() * tether.length,
        segments,
        lumping,
    );
    if let Some(t) = tips {
        masses[0] += t.chaser;
        masses[segments] += t.target;
    }
    Ok(AxialModel {
        stiffness: chain_stiffness(k, segments + 1),
        mass: DMatrix::from_diagonal(&DVector::from_vec(masses)),
        rigid_mode: DVector::from_element(segments + 1, 1.0),
    })
}

/// The tridiagonal stiffness of a chain of `nodes` nodes joined by equal springs k (Eq. 31).
fn chain_stiffness(k: f64, nodes: usize) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(nodes, nodes);
    for i in 0..nodes - 1 {
        m[(i, i)] += k;
        m[(i + 1, i + 1)] += k;
        m[(i, i + 1)] -= k;
        m[(i + 1, i)] -= k;
    }
    m
}

/// Nodal coordinates per ANCF node: position r (3) and slope rₓ (3).
pub const ANCF_NODE_COORDINATES: usize = 6;
/// Offsets of the axial coordinates (x of r, x of rₓ) within a node.
pub const ANCF_AXIAL_OFFSETS: [usize; 2] = [0, 3];

/// The full 3-D assembly of an ANCF tether at its straight unstressed reference state.
#[derive(Debug, Clone, PartialEq)]
pub struct AncfAssembly {
    /// Number of elements n.
    pub elements: usize,
    /// Assembled tangent stiffness over all 6(n + 1) coordinates.
    pub stiffness: DMatrix<f64>,
    /// Assembled consistent mass over all 6(n + 1) coordinates.
    pub mass: DMatrix<f64>,
}

impl AncfAssembly {
    /// Assembles n = `elements` ≥ 1 elements of length L/n along x, from x = 0 to x = L, over
    /// all 6(n + 1) coordinates (a diagnostic of the axial decoupling; [`ancf`] does not form
    /// these matrices).
    ///
    /// # Errors
    /// [`Error::Modal`] if `elements` is 0 or 6(n + 1) exceeds 3·[`MAX_DOF`].
    pub fn new(tether: &TetherConfig, elements: usize) -> Result<Self, Error> {
        if elements == 0 {
            return Err(Error::Modal {
                reason: "an ANCF tether needs at least one element".into(),
            });
        }
        if elements
            .saturating_add(1)
            .saturating_mul(ANCF_NODE_COORDINATES)
            > 3 * MAX_DOF
        {
            return Err(Error::Modal {
                reason: format!("{elements} ANCF elements are too many for the 3-D assembly"),
            });
        }
        let l = tether.length / elements as f64;
        let cable = taut_cable(tether, l);
        let element_mass = cable.mass_matrix();
        let size = ANCF_NODE_COORDINATES * (elements + 1);
        let mut stiffness = DMatrix::zeros(size, size);
        let mut mass = DMatrix::zeros(size, size);
        let mut eval = AncfEval::default();
        let zero = ElementVector::zeros();
        for i in 0..elements {
            let p0 = Vector3::new(i as f64 * l, 0.0, 0.0);
            let p1 = Vector3::new((i + 1) as f64 * l, 0.0, 0.0);
            let e = AncfCable::straight(&p0, &p1, l);
            cable.evaluate(&e, &zero, true, &mut eval);
            let offset = ANCF_NODE_COORDINATES * i;
            for r in 0..12 {
                for c in 0..12 {
                    stiffness[(offset + r, offset + c)] += eval.stiffness[(r, c)];
                    mass[(offset + r, offset + c)] += element_mass[(r, c)];
                }
            }
        }
        Ok(Self {
            elements,
            stiffness,
            mass,
        })
    }

    /// Global indices of the axial coordinates, node by node: [x₀, xₓ₀, x₁, xₓ₁, …].
    pub fn axial_indices(&self) -> Vec<usize> {
        (0..=self.elements)
            .flat_map(|n| ANCF_AXIAL_OFFSETS.map(|o| ANCF_NODE_COORDINATES * n + o))
            .collect()
    }

    /// The largest |entry| of the axial–transverse coupling blocks of (K, M), relative to the
    /// largest |entry| of each matrix. Zero (to round-off) at the straight reference state.
    pub fn axial_coupling(&self) -> (f64, f64) {
        let axial = self.axial_indices();
        let size = self.mass.nrows();
        let is_axial: Vec<bool> = (0..size).map(|i| axial.contains(&i)).collect();
        let relative = |a: &DMatrix<f64>| {
            let scale = a.amax();
            let mut worst = 0.0_f64;
            for r in 0..size {
                for c in 0..size {
                    if is_axial[r] != is_axial[c] {
                        worst = worst.max(a[(r, c)].abs());
                    }
                }
            }
            if scale > 0.0 {
                worst / scale
            } else {
                worst
            }
        };
        (relative(&self.stiffness), relative(&self.mass))
    }

    /// The axial sub-problem (2(n + 1) coordinates), with the bodies' masses added to the first
    /// and last node's axial position (Eq. 37).
    pub fn axial_model(&self, tips: Option<TipMasses>) -> AxialModel {
        let axial = self.axial_indices();
        let pick = |a: &DMatrix<f64>| {
            DMatrix::from_fn(axial.len(), axial.len(), |r, c| a[(axial[r], axial[c])])
        };
        let stiffness = pick(&self.stiffness);
        let mut mass = pick(&self.mass);
        if let Some(t) = tips {
            let last = axial.len() - 2;
            mass[(0, 0)] += t.chaser;
            mass[(last, last)] += t.target;
        }
        let rigid_mode = DVector::from_fn(axial.len(), |i, _| if i % 2 == 0 { 1.0 } else { 0.0 });
        AxialModel {
            stiffness,
            mass,
            rigid_mode,
        }
    }
}

/// Indices of the axial coordinates within one element vector e = [r₁, r₁ₓ, r₂, r₂ₓ].
const ELEMENT_AXIAL: [usize; 4] = [0, 3, 6, 9];

/// The largest axial–transverse entry of a 12 × 12 element matrix relative to its largest entry.
fn element_coupling(a: &ElementMatrix) -> f64 {
    let scale = a.amax();
    let mut worst = 0.0_f64;
    for r in 0..12 {
        for c in 0..12 {
            if ELEMENT_AXIAL.contains(&r) != ELEMENT_AXIAL.contains(&c) {
                worst = worst.max(a[(r, c)].abs());
            }
        }
    }
    if scale > 0.0 {
        worst / scale
    } else {
        worst
    }
}

/// The ANCF tether of `elements` elements as an axial eigenproblem (Eqs. 32–37): for each
/// element, the axial 4 × 4 blocks (rows/columns [0, 3, 6, 9]) of its mass matrix and of its
/// tangent stiffness at the straight unstressed state, assembled over the 2(n + 1) axial
/// coordinates [x₀, xₓ₀, x₁, xₓ₁, …]; the tip masses are added to x₀ and x_n (Eq. 37).
///
/// # Errors
/// [`Error::Modal`] if `elements` is 0, 2(n + 1) exceeds [`MAX_DOF`], or an element's
/// axial–transverse coupling exceeds [`AXIAL_COUPLING_TOLERANCE`] (which would mean the
/// element kernel is not the straight-state cable the axial analysis assumes).
pub fn ancf(
    tether: &TetherConfig,
    elements: usize,
    tips: Option<TipMasses>,
) -> Result<AxialModel, Error> {
    if elements == 0 {
        return Err(Error::Modal {
            reason: "an ANCF tether needs at least one element".into(),
        });
    }
    check_size(
        "ANCF elements",
        elements,
        elements.saturating_add(1).saturating_mul(2),
    )?;
    let l = tether.length / elements as f64;
    let cable = taut_cable(tether, l);
    let element_mass = cable.mass_matrix();
    let size = 2 * (elements + 1);
    let mut stiffness = DMatrix::zeros(size, size);
    let mut mass = DMatrix::zeros(size, size);
    let mut eval = AncfEval::default();
    let zero = ElementVector::zeros();
    for i in 0..elements {
        let p0 = Vector3::new(i as f64 * l, 0.0, 0.0);
        let p1 = Vector3::new((i + 1) as f64 * l, 0.0, 0.0);
        cable.evaluate(&AncfCable::straight(&p0, &p1, l), &zero, true, &mut eval);
        for (name, a) in [("stiffness", &eval.stiffness), ("mass", &element_mass)] {
            let coupling = element_coupling(a);
            if coupling > AXIAL_COUPLING_TOLERANCE {
                return Err(Error::Modal {
                    reason: format!(
                        "ANCF element {i}: axial-transverse {name} coupling {coupling:e} at the \
                         straight reference state"
                    ),
                });
            }
        }
        let offset = 2 * i;
        for (r, &er) in ELEMENT_AXIAL.iter().enumerate() {
            for (c, &ec) in ELEMENT_AXIAL.iter().enumerate() {
                stiffness[(offset + r, offset + c)] += eval.stiffness[(er, ec)];
                mass[(offset + r, offset + c)] += element_mass[(er, ec)];
            }
        }
    }
    if let Some(t) = tips {
        mass[(0, 0)] += t.chaser;
        mass[(size - 2, size - 2)] += t.target;
    }
    let rigid_mode = DVector::from_fn(size, |i, _| if i % 2 == 0 { 1.0 } else { 0.0 });
    Ok(AxialModel {
        stiffness,
        mass,
        rigid_mode,
    })
}
