//! The assembled tethered system: rigid bodies, tether elements and joints over one
//! degree-of-freedom map (paper Section 2).
//!
//! # Coordinates
//! Positions `q` (length `nq`) and velocities `v` (length `nv`):
//!
//! | block | q | v |
//! |---|---|---|
//! | body b (0 chaser, 1 target) | centre **r** (3), unit quaternion (4, scalar first) | **v** (3, inertial), **ω** (3, body frame) |
//! | point mass (lumped node, junction P) | **x** (3) | **ẋ** (3) |
//! | ANCF node | **r**, **r**ₓ (6) | **ṙ**, **ṙ**ₓ (6) |
//!
//! With body-frame angular velocities the mass matrix M (nv×nv) is constant: m I and J for the
//! bodies (Eqs. 2–3), point masses, and the consistent ANCF mass (Eq. 10). The equations of
//! motion are M v̇ = f(q, v) − Gᵀλ, with f the generalised applied force (tether forces,
//! gyroscopic torque −ω×Jω), G the joint Jacobian and λ the joint forces (Eq. 15);
//! q̇ = N(q) v (identity except the quaternion rate, see [`crate::math::rotation::quaternion_rate`]).
//!
//! # Tether mass at the attachments
//! Every model carries the whole tether mass ρA·L (and the sub-tethers'), split as the modal
//! analysis splits it ([`crate::modal::discrete`]):
//!
//! - lumped mass: the chain's node masses of [`crate::model::lumping::node_masses`]; an end
//!   node at a body's attachment point is carried by that body (the modal analysis adds m_S,
//!   m_T to the end nodes: the same masses moving together), an end node at the junction P is
//!   summed into P;
//! - single-tether dumbbell: m_t/2 at each attachment, carried by the bodies (the modal
//!   dumbbell of the tether alone, Eqs. 28–30, m₁ = m₂ = m_t/2);
//! - sub-tether dumbbell: the junction P carries the main tether's and the sub-tethers' mass
//!   (Eq. 4), the bodies none;
//! - ANCF: the consistent element mass (Eq. 10), the end nodes joined to the bodies.
//!
//! A body carrying a point mass m at its attachment offset **u** gets mass m_b + m and inertia
//! J + m(|**u**|²I − **uu**ᵀ) about its own centre, which stays the reference point: the first
//! moment m**u** is not represented (on the Kevlar dumbbell the true centre of mass of chaser
//! plus 141 kg lies 0.28 m towards the attachment). Axial (tether-direction) motion is exact;
//! this keeps M constant and block diagonal.
//!
//! # Joints
//! Sphere joints (Eq. 16) tie two points: Φ = **p**_a − **p**_b = 0. The ANCF tether's end
//! nodes are joined to the bodies' attachment points and, in the sub-tether configuration, the
//! four sub-tethers' first nodes to the main tether's last node (positions only: the junction is
//! a pin, not the six-coordinate tie Eq. 21 reads as, see validation/NOTES.md, "The junction as
//! a pin"). They are enforced at
//! acceleration level with Baumgarte stabilisation, Φ̈ + 2ω_b Φ̇ + ω_b² Φ = 0 (Eq. 20).

mod assembly;
pub mod load;
pub mod point;
pub mod reel;
pub mod settle;
mod tethers;

use std::sync::Arc;

use nalgebra::{DMatrix, Matrix3, Vector3, Vector4};

use crate::config::{Config, ModelKind, Settle};
use crate::math::banded::BandedCholesky;
use crate::math::dense::solve_in_place;
use crate::math::gauss::{gauss_legendre, GaussRule};
use crate::math::rotation::d_rotate_transpose;
use crate::math::rotation::skew;
use crate::math::sparse::Sink;
use crate::model::ancf::{AncfCable, AncfEval, ElementVector};
use crate::model::orbit::OrbitField;
use crate::model::spring::SpringDamper;
use assembly::Assembly;
use load::Load;
use point::{BodyFrame, Point};
use reel::{Reel, ReelElement};

/// Rate κ (1/s) of the quaternion-norm stabilisation in the kinematics
/// q̇ = ½ q⊗(0, ω) − κ(|q|² − 1) q: drift of |q| decays like e^{−2κt}. Slow against every
/// physical rate that matters here, far below what would limit an explicit step.
pub const QUATERNION_NORM_RATE: f64 = 1.0;

/// A rigid body (Eqs. 2–3).
#[derive(Debug, Clone)]
pub struct RigidBody {
    /// Mass, kg.
    pub mass: f64,
    /// Inertia about the centre of mass, body frame, kg·m².
    pub inertia: Matrix3<f64>,
    /// Inverse inertia.
    pub inertia_inv: Matrix3<f64>,
    /// Half extents of the box drawn for it, m.
    pub half_extents: Vector3<f64>,
    /// Offset of [r, quaternion] in q.
    pub qoff: usize,
    /// Offset of [v, ω] in v.
    pub voff: usize,
}

impl RigidBody {
    /// Makes a point mass `mass` at the body-frame offset `local` part of the body: adds it to
    /// the mass, and its inertia about the body centre, m(|u|²I − uuᵀ), to the inertia. The
    /// reference point stays the body centre (the first moment m·u, which would shift the centre
    /// of mass by m·u/(m_b + m), is not represented), so M stays constant and block diagonal.
    /// This is how the tether mass at an attachment point moves with the body (the module
    /// documentation's *Tether mass at the attachments*).
    fn carry(&mut self, mass: f64, local: &Vector3<f64>) {
        self.mass += mass;
        self.inertia +=
            (Matrix3::identity() * local.norm_squared() - local * local.transpose()) * mass;
        self.inertia_inv = self
            .inertia
            .try_inverse()
            .expect("a positive-definite inertia plus a point mass's stays invertible");
    }
}

/// A point mass (a lumped node, or the junction P of the dumbbell sub-tether model, Eq. 4).
#[derive(Debug, Clone, Copy)]
pub struct PointMass {
    /// Mass, kg.
    pub mass: f64,
    /// Offset in q.
    pub q: usize,
    /// Offset in v.
    pub v: usize,
}

/// A tension-only spring–damper between two points; the force on `a` is +T·d̂ with
/// d = p_b − p_a, the force on `b` is its opposite.
#[derive(Debug, Clone, Copy)]
pub struct SpringLink {
    /// The element kernel.
    pub element: SpringDamper,
    /// First end.
    pub a: Point,
    /// Second end.
    pub b: Point,
}

/// An ANCF node whose slope norm |r′| falls below this has let the cable next to it shorten
/// to a tenth of its natural length: a tension-only cable pushed end-on, which offers no axial
/// resistance, while its bending stiffness (the curvature of Eq. 13 grows as |r′|⁻³) resists
/// the buckled shape a real tether would take. The curvature term becomes singular as
/// |r′| → 0 and the energy then grows whatever the step (the Kevlar sweep at ω₀ = 0.36 rad/s,
/// 20, 40 and 80 elements, RK4 at 1×, ½× and ¼× its step: |r′| = 0.31 at 9.0 s, 0.11 at 9.4 s
/// at the target's end node, then the energy doubles by 9.5–9.65 s). A run is stopped there
/// ([`crate::solve::solve_system_into`]) and says so. Not higher: runs whose slope passes 0.5
/// and recovers are converged in the step (the paper's separating start with the ANCF cable,
/// |ω| at 5 s moved 7.7e-7 rad/s by halving the RK4 step; a threshold of 0.5 stopped it at
/// 3.69 s).
pub const ANCF_COLLAPSE_SLOPE: f64 = 0.1;

/// A chain of ANCF cable elements of equal natural length/// A chain of ANCF cable elements of equal natural length; node k's six coordinates are at
/// q[q + 6k ..], v[v + 6k ..].
#[derive(Debug, Clone, Copy)]
pub struct AncfTether {
    /// The element kernel (all elements alike).
    pub element: AncfCable,
    /// Number of elements.
    pub elements: usize,
    /// Offset of node 0 in q.
    pub q: usize,
    /// Offset of node 0 in v.
    pub v: usize,
}

impl AncfTether {
    /// The Point of node k's position.
    pub fn node(&self, k: usize) -> Point {
        Point::Node {
            q: self.q + 6 * k,
            v: self.v + 6 * k,
        }
    }
}

/// A sphere joint Φ = p_a − p_b = 0 (Eq. 16).
#[derive(Debug, Clone, Copy)]
pub struct SphereJoint {
    /// First point.
    pub a: Point,
    /// Second point.
    pub b: Point,
}

/// Where a tension is read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TensionProbe {
    /// The tension of spring link i.
    Spring(usize),
    /// The magnitude |λ_j| of the force joint j transmits (N): for a joint between a body
    /// and a tether end, the force the tether exerts on the body.
    Joint(usize),
    /// The axial force of element `element` of ANCF tether `tether` at ξ.
    Ancf {
        /// Tether index.
        tether: usize,
        /// Element index.
        element: usize,
        /// Local coordinate in [0, 1].
        xi: f64,
    },
}

/// |λ_j| (N): the magnitude of joint j's force in the joint forces `lambda`.
pub fn joint_force_magnitude(lambda: &[f64], j: usize) -> f64 {
    Vector3::from_column_slice(&lambda[3 * j..3 * j + 3]).norm()
}

/// An error assembling a system from a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scenario `{scenario}`: {reason}")]
pub struct AssemblyError {
    /// Scenario name.
    pub scenario: String,
    /// What cannot be assembled, by name.
    pub reason: String,
}

/// Largest initial engineering strain of a tether accepted by [`System::new`] (10 %): beyond
/// it the linear-elastic tether models do not apply, and such a start is almost always a
/// mistake in the scenario's positions.
pub const MAX_INITIAL_STRAIN: f64 = 0.1;

/// The assembled system.
#[derive(Debug, Clone)]
pub struct System {
    /// Scenario name.
    pub name: String,
    /// The tether model.
    pub model: ModelKind,
    /// Chaser (0) and target (1).
    pub bodies: Vec<RigidBody>,
    /// Point masses.
    pub point_masses: Vec<PointMass>,
    /// ANCF tethers (main first, then sub-tethers).
    pub ancf: Vec<AncfTether>,
    /// Spring–damper links.
    pub springs: Vec<SpringLink>,
    /// Sphere joints; joint j owns constraint rows 3j..3j+3.
    pub joints: Vec<SphereJoint>,
    /// Number of position coordinates.
    pub nq: usize,
    /// Number of velocity coordinates.
    pub nv: usize,
    /// The force the tether exerts on the chaser, at its attachment: the spring tension
    /// (springs), the joint force |λ| (ANCF).
    pub chaser_tension: TensionProbe,
    /// The tether's own axial force at its chaser end: the spring tension (springs), the ANCF
    /// element's N at ξ = 0.
    pub chaser_axial_force: TensionProbe,
    /// The force each sub-tether exerts on the target at its anchor (sub-tether
    /// configuration), as [`System::chaser_tension`].
    pub sub_tensions: Vec<TensionProbe>,
    /// Baumgarte ω_b, 1/s.
    pub baumgarte: f64,
    /// Axial stiffness EA/L₀ of the whole main tether, N/m.
    pub main_tether_stiffness: f64,
    /// Natural length L₀ of the main tether, m.
    pub main_tether_length: f64,
    /// The mass matrix as (row, col, value) entries in v-space (duplicates summed).
    pub mass_entries: Vec<(usize, usize, f64)>,
    mass_solver: MassSolver,
    translational: Vec<(usize, usize, usize)>,
    initial_q: Vec<f64>,
    initial_v: Vec<f64>,
    joint_force_work: JointForceCache,
    /// The reference orbit's field (`[orbit]`), `None` in an inertial frame without fields.
    pub orbit: Option<OrbitField>,
    /// External loads on the bodies (the scenario's thrusts, and any a library user adds with
    /// [`System::add_load`] before building the DAE).
    pub loads: Vec<Arc<dyn Load>>,
    /// What settling the start found (`[initial] settle = "relative-equilibrium"`), `None`
    /// for a start as placed.
    pub settled: Option<settle::Settled>,
    /// The reel at the chaser (`[reel]`), `None` for a tether of fixed natural length.
    pub reel: Option<Reel>,
    /// The scenario's controller (`[control]`), made anew for each run
    /// ([`crate::control::built_in`]); `None`: open loop.
    pub control: Option<crate::config::ControlConfig>,
    /// The force on the chaser a controller holds ([`load::HeldForce`], also one of
    /// `loads`), made by the run for a controller ([`crate::solve::solve_system_controlled`]).
    pub held_force: Option<Arc<load::HeldForce>>,
    /// The main tether's ends: the chaser's attachment, and the target's attachment or (in the
    /// sub-tether configuration) the junction P, whose sub-tethers' forces on the target all
    /// pass through P (so their torque about its centre is that of their sum acting at P).
    /// What a controller measures the tether's span and lever on the target from
    /// ([`crate::control::measure`]).
    pub main_tether_ends: [Point; 2],
    /// The tension a controller aims at, from each of its updates to the next (empty for a
    /// controller without one): written by the run, read into [`crate::solve::Record`].
    pub commanded_tension: load::CommandLog<f64>,
}

/// Gauss points per ANCF element for the orbit field: 4 integrate the mass matrix's degree-6
/// integrand SᵀS exactly, so a field linear in r (Clohessy–Wiltshire, centrifugal, Coriolis)
/// gives exactly (M ⊗ operator)·e, consistent with the element's mass.
pub const ORBIT_QUADRATURE_POINTS: usize = 4;

fn orbit_rule() -> GaussRule {
    gauss_legendre(ORBIT_QUADRATURE_POINTS)
}

/// Buffers for reading the joint forces λ at a state (`System::joint_forces`), made on first
/// use and kept; a clone starts empty.
#[derive(Debug, Default)]
struct JointForceCache(std::sync::Mutex<Option<(Workspace, Vec<f64>)>>);

impl Clone for JointForceCache {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// Offsets of the Jacobian blocks in the caller's matrix.
#[derive(Debug, Clone, Copy)]
pub struct JacobianColumns {
    /// First row of the block written.
    pub row: usize,
    /// Column of `q[0]`.
    pub q: usize,
    /// Column of `v[0]`.
    pub v: usize,
}

/// The frames of the two bodies (chaser, target) at (q, v).
fn body_frames(bodies: &[RigidBody], q: &[f64], v: &[f64]) -> [BodyFrame; 2] {
    [0, 1].map(|k| BodyFrame::new(bodies[k].qoff, bodies[k].voff, q, v))
}

impl System {
    /// Assembles the system of `config` with its tether model `config.model.kind`, in steps
    /// (`system/assembly.rs`, `system/tethers.rs`): bodies, tether ends, the tether model,
    /// loads, then the mass matrix and its solver.
    pub fn new(config: &Config) -> Result<System, AssemblyError> {
        let mut parts = Assembly::with_bodies(config)?;
        let ends = parts.tether_ends(config)?;
        let (chaser_tension, chaser_axial_force) = match config.model.kind {
            ModelKind::Dumbbell => parts.dumbbell(config, &ends),
            ModelKind::LumpedMass => parts.lumped_mass(config, &ends),
            ModelKind::Ancf => parts.ancf_cables(config, &ends),
        };
        let mut system = parts.into_system(config, chaser_tension, chaser_axial_force);
        system.reel = config.reel.as_ref().map(|r| {
            let (element, nominal) = match chaser_tension {
                TensionProbe::Spring(i) => (
                    ReelElement::Spring(i),
                    system.springs[i].element.rest_length,
                ),
                _ => (ReelElement::Ancf(0), system.ancf[0].element.length),
            };
            let mut reel = Reel::new(r, element, nominal, config.tether.length);
            reel.controlled = config.control.is_some();
            reel
        });
        system.control = config.control.clone();
        system.loads = assembly::scenario_loads(config, system.orbit);
        system.mass_entries = system.assemble_mass();
        system.translational = system.find_translational_blocks();
        system.mass_solver = MassSolver::new(&system).map_err(|e| assembly::fail(config, e))?;
        if config.initial.settle == Settle::RelativeEquilibrium {
            let settled = system
                .settle(config.initial.assembly_angular_velocity)
                .map_err(|e| assembly::fail(config, e))?;
            system.settled = Some(settled);
        }
        Ok(system)
    }

    /// Total mass, kg: bodies (with what they carry), point masses and ANCF tethers.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum::<f64>()
            + self.point_masses.iter().map(|p| p.mass).sum::<f64>()
            + self
                .ancf
                .iter()
                .map(|t| t.element.mass_per_length * t.element.length * t.elements as f64)
                .sum::<f64>()
    }

    /// Number of constraint equations (3 per joint).
    pub fn nc(&self) -> usize {
        3 * self.joints.len()
    }

    /// The initial positions and velocities (bodies as the scenario says, tethers straight
    /// between their ends, node velocities interpolated linearly between the ends' velocities).
    pub fn initial_state(&self) -> (Vec<f64>, Vec<f64>) {
        (self.initial_q.clone(), self.initial_v.clone())
    }

    /// Takes over the commands a controller gave `source` (a copy of this system: the run's
    /// own, which the run's controller writes to) that this copy has not seen: the reel's held
    /// rates. (The held chaser force is one shared object already.)
    pub fn follow_commands(&self, source: &System) {
        if let (Some(mine), Some(theirs)) = (&self.reel, &source.reel) {
            mine.holds.catch_up(&theirs.holds);
        }
    }

    /// Replaces the initial positions and velocities (a restart from a saved state,
    /// [`crate::output::state`]); the DAE makes the accelerations and joint forces consistent
    /// with them as at any start. The lengths must be nq and nv.
    pub fn set_initial_state(&mut self, q: &[f64], v: &[f64]) -> Result<(), String> {
        if q.len() != self.nq || v.len() != self.nv {
            return Err(format!(
                "{} coordinates and {} velocities, the system has {} and {}",
                q.len(),
                v.len(),
                self.nq,
                self.nv
            ));
        }
        self.initial_q = q.to_vec();
        self.initial_v = v.to_vec();
        Ok(())
    }

    /// The two bodies' frames at (q, v).
    pub fn frames(&self, q: &[f64], v: &[f64]) -> [BodyFrame; 2] {
        body_frames(&self.bodies, q, v)
    }

    /// Pairs (q offset, v offset, length) of the coordinates whose rate is their velocity
    /// (everything but the quaternions).
    pub fn translational_blocks(&self) -> &[(usize, usize, usize)] {
        &self.translational
    }

    fn find_translational_blocks(&self) -> Vec<(usize, usize, usize)> {
        let mut out: Vec<(usize, usize, usize)> =
            self.bodies.iter().map(|b| (b.qoff, b.voff, 3)).collect();
        out.extend(self.point_masses.iter().map(|p| (p.q, p.v, 3)));
        out.extend(self.ancf.iter().map(|t| (t.q, t.v, 6 * (t.elements + 1))));
        out
    }

    fn assemble_mass(&self) -> Vec<(usize, usize, f64)> {
        let mut m = Vec::new();
        for b in &self.bodies {
            for i in 0..3 {
                m.push((b.voff + i, b.voff + i, b.mass));
                for j in 0..3 {
                    m.push((b.voff + 3 + i, b.voff + 3 + j, b.inertia[(i, j)]));
                }
            }
        }
        for p in &self.point_masses {
            for i in 0..3 {
                m.push((p.v + i, p.v + i, p.mass));
            }
        }
        for t in &self.ancf {
            let me = t.element.mass_matrix();
            for k in 0..t.elements {
                let o = t.v + 6 * k;
                for i in 0..12 {
                    for j in 0..12 {
                        if me[(i, j)] != 0.0 {
                            m.push((o + i, o + j, me[(i, j)]));
                        }
                    }
                }
            }
        }
        // Sum duplicates.
        m.sort_by_key(|e| (e.0, e.1));
        let mut out: Vec<(usize, usize, f64)> = Vec::with_capacity(m.len());
        for e in m {
            match out.last_mut() {
                Some(last) if last.0 == e.0 && last.1 == e.1 => last.2 += e.2,
                _ => out.push(e),
            }
        }
        out
    }

    /// x ← M⁻¹ x.
    pub fn mass_solve(&self, x: &mut [f64]) {
        self.mass_solver.solve(self, x);
    }

    /// Adds an external load (its Jacobian entries become part of the pattern of a DAE built
    /// afterwards).
    pub fn add_load(&mut self, load: Arc<dyn Load>) {
        self.loads.push(load);
    }

    /// Whether external loads (thrust) can do work on the system, so its energy is not
    /// conserved and an energy rise says nothing of the integrator's stability: true with any
    /// load. The one rule behind RK4's energy stop and the RK4 step search of
    /// [`crate::compare::largest_stable_rk4_step`].
    pub fn loads_do_work(&self) -> bool {
        !self.loads.is_empty() || self.reel.as_ref().is_some_and(|r| !r.is_locked())
    }

    /// Every load's breakpoints ([`Load::breakpoints`]) and the reel's pay-out schedules'
    /// ([`Reel::breakpoints`]), s, ascending, each once.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut t: Vec<f64> = self.loads.iter().flat_map(|l| l.breakpoints()).collect();
        if let Some(reel) = &self.reel {
            t.extend(reel.breakpoints());
        }
        t.retain(|t| t.is_finite());
        t.sort_by(f64::total_cmp);
        t.dedup();
        t
    }

    /// Spring link i's element at time t (s): the reel's natural length on the reel-end
    /// element ([`reel`]), the built element elsewhere.
    pub fn spring_element(&self, i: usize, t: f64) -> SpringDamper {
        match &self.reel {
            Some(reel) if reel.element == ReelElement::Spring(i) => {
                reel.spring(&self.springs[i].element, t)
            }
            _ => self.springs[i].element,
        }
    }

    /// l̇₁/l₁ (1/s) of `element` at time t: the reel's rate over the reel-end element's natural
    /// length; 0 for every other element. The Kelvin–Voigt damping acts on the material strain
    /// rate ε̇ = ∂ε/∂e·ė + ∂ε/∂l₁·l̇₁, and since the strain depends on the element's positions
    /// and natural length only through x/l₁, ∂ε/∂l₁·l̇₁ is the strain rate of the node
    /// velocities −(l̇₁/l₁)·x: paying out at a steady rate stretches the element's natural
    /// length with its span and damps nothing ([`System::spring_rate`],
    /// [`System::ancf_rates`]).
    pub fn reel_stretch_rate(&self, element: ReelElement, t: f64) -> f64 {
        match &self.reel {
            Some(reel) if reel.element == element && !reel.is_locked() => {
                reel.rate(t) / reel.element_length(t)
            }
            _ => 0.0,
        }
    }

    /// The rate w (m/s) spring link i's damper sees for d = p_b − p_a and w = v_b − v_a at t:
    /// w − (l̇₁/l₁)·d ([`System::reel_stretch_rate`]).
    pub fn spring_rate(
        &self,
        i: usize,
        t: f64,
        d: &Vector3<f64>,
        w: &Vector3<f64>,
    ) -> Vector3<f64> {
        let s = self.reel_stretch_rate(ReelElement::Spring(i), t);
        if s == 0.0 {
            *w
        } else {
            w - d * s
        }
    }

    /// The nodal rates ė element k of ANCF tether `tether` damps at t: ė with the nodal
    /// positions' rates less (l̇₁/l₁)·r ([`System::reel_stretch_rate`]; the slopes' as they are).
    pub fn ancf_rates(
        &self,
        tether: usize,
        k: usize,
        t: f64,
        e: &ElementVector,
        ed: &ElementVector,
    ) -> ElementVector {
        let s = if k == 0 {
            self.reel_stretch_rate(ReelElement::Ancf(tether), t)
        } else {
            0.0
        };
        let mut out = *ed;
        if s != 0.0 {
            for i in (0..3).chain(6..9) {
                out[i] -= s * e[i];
            }
        }
        out
    }

    /// Element k of ANCF tether `tether` at time t (s), as [`System::spring_element`].
    pub fn ancf_element(&self, tether: usize, k: usize, t: f64) -> AncfCable {
        match &self.reel {
            Some(reel) if k == 0 && reel.element == ReelElement::Ancf(tether) => {
                reel.ancf(&self.ancf[tether].element, t)
            }
            _ => self.ancf[tether].element,
        }
    }

    /// The power the reel delivers to the tether at (t, q, v), W: (∂V/∂l₁)·L̇ with V the
    /// reel-end element's strain energy at fixed positions ([`reel`]); 0 without a reel. The
    /// spring's derivative is closed-form, the ANCF element's a central difference of its
    /// strain energy over ±1e-6·l₁ (truncation ~1e-12 relative, round-off ~1e-10).
    pub fn reel_power(&self, t: f64, q: &[f64], v: &[f64]) -> f64 {
        let Some(reel) = &self.reel else {
            return 0.0;
        };
        let rate = reel.rate(t);
        if rate == 0.0 {
            return 0.0;
        }
        let dv_dl = match reel.element {
            ReelElement::Spring(i) => {
                let frames = self.frames(q, v);
                let s = &self.springs[i];
                let d = (s.b.position(&frames, q) - s.a.position(&frames, q)).norm();
                let e = self.spring_element(i, t);
                let l = e.rest_length;
                // V = ½·EA·(d − l)²/l with EA = k·l: ∂V/∂l = −EA·(d − l)/l − ½·EA·(d − l)²/l².
                let ea = e.stiffness * l;
                let x = (d - l).max(0.0);
                -ea * x / l - 0.5 * ea * x * x / (l * l)
            }
            ReelElement::Ancf(k) => {
                let tether = &self.ancf[k];
                let e = ElementVector::from_column_slice(&q[tether.q..tether.q + 12]);
                let element = self.ancf_element(k, 0, t);
                let h = 1e-6 * element.length;
                let at = |l: f64| {
                    AncfCable {
                        length: l,
                        ..element
                    }
                    .strain_energy(&e)
                };
                (at(element.length + h) - at(element.length - h)) / (2.0 * h)
            }
        };
        dv_dl * rate
    }

    /// Generalised applied force f(t, q, v) (length nv): tether forces, gyroscopic torques, and
    /// with an orbit its field on every mass point and the gravity-gradient torques, plus the
    /// external loads at time t (s). With `jac`, also adds ∂f/∂q and ∂f/∂v at the given offsets.
    /// Without orbit and loads the time is not read and nothing is added to the passive system.
    pub fn forces(
        &self,
        t: f64,
        q: &[f64],
        v: &[f64],
        f: &mut [f64],
        mut jac: Option<(&mut Sink, JacobianColumns)>,
    ) {
        let frames = self.frames(q, v);
        f.iter_mut().for_each(|x| *x = 0.0);
        // Gyroscopic torque −ω × Jω (Eq. 3).
        for (b, fr) in self.bodies.iter().zip(&frames) {
            let jw = b.inertia * fr.omega;
            let g = -fr.omega.cross(&jw);
            for i in 0..3 {
                f[b.voff + 3 + i] += g[i];
            }
            if let Some((sink, c)) = jac.as_mut() {
                let d = skew(&jw) - skew(&fr.omega) * b.inertia;
                sink.add3(c.row + b.voff + 3, c.v + b.voff + 3, &d);
            }
        }
        // Spring–dampers (Eqs. 1, 5).
        for (i, s) in self.springs.iter().enumerate() {
            let d = s.b.position(&frames, q) - s.a.position(&frames, q);
            let w = s.b.velocity(&frames, v) - s.a.velocity(&frames, v);
            let mut st = self
                .spring_element(i, t)
                .evaluate(&d, &self.spring_rate(i, t, &d, &w));
            // The damper's rate w − (l̇₁/l₁)·d depends on d too.
            let shift = self.reel_stretch_rate(ReelElement::Spring(i), t);
            if shift != 0.0 {
                st.dforce_dd -= st.dforce_dw * shift;
            }
            s.a.apply_force(&frames, &st.force, f);
            s.b.apply_force(&frames, &(-st.force), f);
            if let Some((sink, c)) = jac.as_mut() {
                let ends = [(&s.a, 1.0), (&s.b, -1.0)];
                for (rp, rs) in ends {
                    let brow = rp.velocity_jacobian_v(&frames);
                    for (cp, cs) in ends {
                        // d and w depend on b with +, on a with −: sign −cs.
                        let sign = -rs * cs;
                        let blocks = [
                            (st.dforce_dd, cp.position_jacobian(&frames), c.q),
                            (st.dforce_dw, cp.velocity_jacobian_q(&frames), c.q),
                            (st.dforce_dw, cp.velocity_jacobian_v(&frames), c.v),
                        ];
                        for (mid, cols, base) in &blocks {
                            brow.add_transposed_product(sink, c.row, &(mid * sign), cols, *base);
                        }
                    }
                    rp.add_force_map_derivative(&frames, &(st.force * rs), sink, c.row, c.q);
                }
            }
        }
        // ANCF cable elements (Eq. 14): M ë = −f_int.
        let mut eval = AncfEval::default();
        for (it, tether) in self.ancf.iter().enumerate() {
            for k in 0..tether.elements {
                let (oq, ov) = (tether.q + 6 * k, tether.v + 6 * k);
                let e = ElementVector::from_column_slice(&q[oq..oq + 12]);
                let ed = ElementVector::from_column_slice(&v[ov..ov + 12]);
                let ed = self.ancf_rates(it, k, t, &e, &ed);
                self.ancf_element(it, k, t)
                    .evaluate(&e, &ed, jac.is_some(), &mut eval);
                // The damped rates ė − (l̇₁/l₁)·r depend on the nodal positions too.
                let shift = if k == 0 {
                    self.reel_stretch_rate(ReelElement::Ancf(it), t)
                } else {
                    0.0
                };
                if shift != 0.0 && jac.is_some() {
                    for j in (0..3).chain(6..9) {
                        for i in 0..12 {
                            eval.stiffness[(i, j)] -= shift * eval.damping[(i, j)];
                        }
                    }
                }
                for i in 0..12 {
                    f[ov + i] -= eval.force[i];
                }
                if let Some((sink, c)) = jac.as_mut() {
                    for j in 0..12 {
                        for i in 0..12 {
                            sink.add(c.row + ov + i, c.q + oq + j, -eval.stiffness[(i, j)]);
                        }
                    }
                    for j in 0..12 {
                        for i in 0..12 {
                            sink.add(c.row + ov + i, c.v + ov + j, -eval.damping[(i, j)]);
                        }
                    }
                }
            }
        }
        if let Some(field) = &self.orbit {
            self.add_orbit_forces(
                field,
                &frames,
                q,
                v,
                f,
                jac.as_mut().map(|(s, c)| (&mut **s, *c)),
            );
        }
        for load in &self.loads {
            let frame = &frames[load.body()];
            let w = load.wrench(t, frame);
            for i in 0..3 {
                f[frame.voff + i] += w.force[i];
                f[frame.voff + 3 + i] += w.torque[i];
            }
            if let Some((sink, c)) = jac.as_mut() {
                load.add_jacobian(t, frame, sink, *c);
            }
        }
    }

    /// The orbit field's generalised forces ([`crate::model::orbit`]): m·field at every body
    /// centre and point mass, ∫ρA Sᵀ field dx over every ANCF element by
    /// [`ORBIT_QUADRATURE_POINTS`]-point Gauss quadrature, and on every body the gravity-gradient
    /// torque and the terms of the frame's rotation. A body's ω is its angular velocity relative
    /// to the Hill frame, so its inertial angular velocity is ω_I = ω + n b with b = Aᵀẑ, and
    /// Euler's equation J ω̇_I + ω_I × Jω_I = T with ḃ = −ω × b gives
    /// J ω̇ = T − ω_I × Jω_I + n J(ω × b); [`System::forces`] has already added −ω × Jω, the
    /// rest is added here.
    fn add_orbit_forces(
        &self,
        field: &OrbitField,
        frames: &[BodyFrame; 2],
        q: &[f64],
        v: &[f64],
        f: &mut [f64],
        mut jac: Option<(&mut Sink, JacobianColumns)>,
    ) {
        let n = field.n;
        let cor = field.coriolis_matrix();
        let z = Vector3::z();
        for (b, fr) in self.bodies.iter().zip(frames) {
            let fv = field.at(&fr.r, &fr.vel);
            let j = &b.inertia;
            let bz = fr.rot.transpose() * z;
            let w = fr.omega;
            let d = field.gradient_direction(&fr.r);
            let u = fr.rot.transpose() * d;
            let (tgg, dtgg) = field.gradient_torque(j, &u);
            let rotating = -(w.cross(&(j * bz)) + bz.cross(&(j * w))) * n
                - bz.cross(&(j * bz)) * (n * n)
                + j * w.cross(&bz) * n;
            let torque = tgg + rotating;
            for i in 0..3 {
                f[b.voff + i] += b.mass * fv.acceleration[i];
                f[b.voff + 3 + i] += torque[i];
            }
            if let Some((sink, c)) = jac.as_mut() {
                sink.add3(c.row + b.voff, c.q + b.qoff, &(fv.d_position * b.mass));
                sink.add3(c.row + b.voff, c.v + b.voff, &(cor * b.mass));
                let d_omega = (skew(&(j * bz)) - skew(&bz) * j - j * skew(&bz)) * n;
                let d_b = -(skew(&w) * j - skew(&(j * w))) * n
                    - (skew(&bz) * j - skew(&(j * bz))) * (n * n)
                    + j * skew(&w) * n;
                let d_quat = d_b * d_rotate_transpose(&fr.quat, &z)
                    + dtgg * d_rotate_transpose(&fr.quat, &d);
                sink.add3xw(c.row + b.voff + 3, c.q + b.qoff + 3, &d_quat, 4);
                // u depends on r only in the exact field (d = R₀x̂ + r); written in both.
                let d_r = match field.gravity {
                    crate::config::GravityModel::Exact => dtgg * fr.rot.transpose(),
                    crate::config::GravityModel::Linear => Matrix3::zeros(),
                };
                sink.add3(c.row + b.voff + 3, c.q + b.qoff, &d_r);
                sink.add3(c.row + b.voff + 3, c.v + b.voff + 3, &d_omega);
            }
        }
        for p in &self.point_masses {
            let x = Vector3::new(q[p.q], q[p.q + 1], q[p.q + 2]);
            let xd = Vector3::new(v[p.v], v[p.v + 1], v[p.v + 2]);
            let fv = field.at(&x, &xd);
            for i in 0..3 {
                f[p.v + i] += p.mass * fv.acceleration[i];
            }
            if let Some((sink, c)) = jac.as_mut() {
                sink.add3(c.row + p.v, c.q + p.q, &(fv.d_position * p.mass));
                sink.add3(c.row + p.v, c.v + p.v, &(cor * p.mass));
            }
        }
        let rule = orbit_rule();
        let vec3 = |x: &[f64], o: usize| Vector3::new(x[o], x[o + 1], x[o + 2]);
        for t in &self.ancf {
            let dm_total = t.element.mass_per_length * t.element.length;
            for k in 0..t.elements {
                let (oq, ov) = (t.q + 6 * k, t.v + 6 * k);
                for (&xi, &wt) in rule.points.iter().zip(rule.weights) {
                    let s = t.element.shape_functions(xi);
                    let dm = dm_total * wt;
                    let mut r = Vector3::zeros();
                    let mut rd = Vector3::zeros();
                    for (i, si) in s.iter().enumerate() {
                        r += vec3(q, oq + 3 * i) * *si;
                        rd += vec3(v, ov + 3 * i) * *si;
                    }
                    let fv = field.at(&r, &rd);
                    for (i, si) in s.iter().enumerate() {
                        for c in 0..3 {
                            f[ov + 3 * i + c] += dm * si * fv.acceleration[c];
                        }
                    }
                    if let Some((sink, c)) = jac.as_mut() {
                        for (i, si) in s.iter().enumerate() {
                            for (jj, sj) in s.iter().enumerate() {
                                let w = dm * si * sj;
                                sink.add3(
                                    c.row + ov + 3 * i,
                                    c.q + oq + 3 * jj,
                                    &(fv.d_position * w),
                                );
                                sink.add3(c.row + ov + 3 * i, c.v + ov + 3 * jj, &(cor * w));
                            }
                        }
                    }
                }
            }
        }
    }

    /// Potential energy of the orbit field (J): the field's potential Φ at every mass point
    /// (the ANCF elements by the quadrature of [`System::forces`]), the gravity-gradient potential
    /// of every body, and −½n² bᵀJb of its rotation with the frame (b = Aᵀẑ). Zero without an
    /// orbit.
    pub fn orbit_potential(&self, q: &[f64], v: &[f64]) -> f64 {
        let Some(field) = &self.orbit else {
            return 0.0;
        };
        let frames = self.frames(q, v);
        let n = field.n;
        let mut e = 0.0;
        for (b, fr) in self.bodies.iter().zip(&frames) {
            let bz = fr.rot.transpose() * Vector3::z();
            let u = fr.rot.transpose() * field.gradient_direction(&fr.r);
            e += b.mass * field.potential(&fr.r) + field.gradient_potential(&b.inertia, &u)
                - 0.5 * n * n * bz.dot(&(b.inertia * bz));
        }
        for p in &self.point_masses {
            e += p.mass * field.potential(&Vector3::new(q[p.q], q[p.q + 1], q[p.q + 2]));
        }
        let rule = orbit_rule();
        for t in &self.ancf {
            let dm_total = t.element.mass_per_length * t.element.length;
            for k in 0..t.elements {
                let el = ElementVector::from_column_slice(&q[t.q + 6 * k..t.q + 6 * k + 12]);
                for (&xi, &wt) in rule.points.iter().zip(rule.weights) {
                    e += dm_total * wt * field.potential(&t.element.position(&el, xi));
                }
            }
        }
        e
    }

    /// Adds −Gᵀλ to `f` (the joint forces: −λ_j at joint j's point a, +λ_j at its point b).
    /// With `jac`, adds ∂(−Gᵀλ)/∂q at the offsets and −Gᵀ at the columns starting at `lcol`.
    pub fn add_joint_forces(
        &self,
        q: &[f64],
        v: &[f64],
        lambda: &[f64],
        f: &mut [f64],
        mut jac: Option<(&mut Sink, JacobianColumns, usize)>,
    ) {
        let frames = self.frames(q, v);
        for (j, joint) in self.joints.iter().enumerate() {
            let l = Vector3::new(lambda[3 * j], lambda[3 * j + 1], lambda[3 * j + 2]);
            joint.a.apply_force(&frames, &(-l), f);
            joint.b.apply_force(&frames, &l, f);
            if let Some((sink, c, lcol)) = jac.as_mut() {
                for (p, s) in [(&joint.a, -1.0), (&joint.b, 1.0)] {
                    p.add_force_map_derivative(&frames, &(l * s), sink, c.row, c.q);
                    p.velocity_jacobian_v(&frames).add_transposed(
                        sink,
                        c.row,
                        &(Matrix3::identity() * s),
                        *lcol + 3 * j,
                    );
                }
            }
        }
    }

    /// Stabilised acceleration-level constraints (Eq. 20 with Baumgarte terms), length nc:
    /// r_j = p̈_a − p̈_b + 2ω_b(ṗ_a − ṗ_b) + ω_b²(p_a − p_b), with p̈ = B·acc + c.
    /// With `jac`, adds its derivatives with respect to q, v and acc (columns from `acol`).
    pub fn constraints(
        &self,
        q: &[f64],
        v: &[f64],
        acc: &[f64],
        out: &mut [f64],
        mut jac: Option<(&mut Sink, JacobianColumns, usize)>,
    ) {
        let frames = self.frames(q, v);
        let wb = self.baumgarte;
        for (j, joint) in self.joints.iter().enumerate() {
            let mut r = Vector3::zeros();
            for (p, s) in [(&joint.a, 1.0), (&joint.b, -1.0)] {
                let term = p.acceleration_linear(&frames, acc)
                    + p.convective_acceleration(&frames)
                    + p.velocity(&frames, v) * (2.0 * wb)
                    + p.position(&frames, q) * (wb * wb);
                r += term * s;
                if let Some((sink, c, acol)) = jac.as_mut() {
                    p.add_constraint_jacobian(
                        &frames,
                        acc,
                        wb,
                        s,
                        sink,
                        c.row + 3 * j,
                        (c.q, c.v, *acol),
                    );
                }
            }
            out[3 * j..3 * j + 3].copy_from_slice(r.as_slice());
        }
    }

    /// Joint residual |Φ|∞ (m) beyond which an integration is declared failed: 1 % of the
    /// larger body's half-diagonal. Baumgarte stabilisation keeps an accurate run orders of
    /// magnitude below it (≤ 1e-6 m in the regression tests).
    pub fn joint_drift_limit(&self) -> f64 {
        0.01 * self
            .bodies
            .iter()
            .map(|b| b.half_extents.norm())
            .fold(0.0, f64::max)
    }

    /// The first ANCF node at q whose slope norm |r′| is below [`ANCF_COLLAPSE_SLOPE`], as
    /// (tether, node, |r′|): tether 0 is the main tether, 1–4 the sub-tethers; nodes count
    /// from the chaser's (main) or the junction's (sub-tethers) end.
    pub fn collapsed_node(&self, q: &[f64]) -> Option<(usize, usize, f64)> {
        self.ancf.iter().enumerate().find_map(|(i, t)| {
            (0..=t.elements).find_map(|k| {
                let o = t.q + 6 * k + 3;
                let slope = (q[o] * q[o] + q[o + 1] * q[o + 1] + q[o + 2] * q[o + 2]).sqrt();
                (slope < ANCF_COLLAPSE_SLOPE).then_some((i, k, slope))
            })
        })
    }

    /// Position-level joint residuals Φ and velocity-level Φ̇, as max-norms (m, m/s).
    pub fn constraint_violation(&self, q: &[f64], v: &[f64]) -> (f64, f64) {
        let frames = self.frames(q, v);
        let mut pos: f64 = 0.0;
        let mut vel: f64 = 0.0;
        for joint in &self.joints {
            let dp = joint.a.position(&frames, q) - joint.b.position(&frames, q);
            let dv = joint.a.velocity(&frames, v) - joint.b.velocity(&frames, v);
            pos = pos.max(dp.amax());
            vel = vel.max(dv.amax());
        }
        (pos, vel)
    }

    /// Position rates q̇ = N(q) v (length nq); `kappa` is the quaternion-norm stabilisation rate.
    pub fn position_rates(&self, q: &[f64], v: &[f64], out: &mut [f64]) {
        for &(oq, ov, n) in self.translational_blocks() {
            out[oq..oq + n].copy_from_slice(&v[ov..ov + n]);
        }
        for b in &self.bodies {
            let quat = Vector4::new(q[b.qoff + 3], q[b.qoff + 4], q[b.qoff + 5], q[b.qoff + 6]);
            let w = Vector3::new(v[b.voff + 3], v[b.voff + 4], v[b.voff + 5]);
            let r = crate::math::rotation::quaternion_rate(&quat, &w, QUATERNION_NORM_RATE);
            out[b.qoff + 3..b.qoff + 7].copy_from_slice(r.as_slice());
        }
    }

    /// Adds ∂q̇/∂q (columns from `qcol`) and ∂q̇/∂v (columns from `vcol`) at rows from `row`.
    pub fn add_position_rate_jacobian(
        &self,
        q: &[f64],
        v: &[f64],
        sink: &mut Sink,
        row: usize,
        qcol: usize,
        vcol: usize,
    ) {
        for &(oq, ov, n) in self.translational_blocks() {
            for i in 0..n {
                sink.add(row + oq + i, vcol + ov + i, 1.0);
            }
        }
        for b in &self.bodies {
            let quat = Vector4::new(q[b.qoff + 3], q[b.qoff + 4], q[b.qoff + 5], q[b.qoff + 6]);
            let w = Vector3::new(v[b.voff + 3], v[b.voff + 4], v[b.voff + 5]);
            let (dq, dw) =
                crate::math::rotation::quaternion_rate_jacobians(&quat, &w, QUATERNION_NORM_RATE);
            for i in 0..4 {
                for j in 0..4 {
                    sink.add(row + b.qoff + 3 + i, qcol + b.qoff + 3 + j, dq[(i, j)]);
                }
                for j in 0..3 {
                    sink.add(row + b.qoff + 3 + i, vcol + b.voff + 3 + j, dw[(i, j)]);
                }
            }
        }
    }

    /// Generalised accelerations and joint forces at (q, v), from the acceleration-level system
    /// [M Gᵀ; G 0][a; λ] = [f; γ] (Eq. 15 with Eq. 20 stabilised), by the Schur complement
    /// on the (few) joint forces: λ = (G M⁻¹ Gᵀ)⁻¹ (G M⁻¹ f + c + 2ω_bΦ̇ + ω_b²Φ), a = M⁻¹(f − Gᵀλ).
    ///
    /// M is constant and block diagonal (bodies, point masses, one banded block per ANCF
    /// tether), and a joint acts on an ANCF node through a constant unit vector, so the tether
    /// part of each column of M⁻¹Gᵀ is constant: [`System::workspace`] computes it once. Per
    /// call the work is one force evaluation, one banded solve (M⁻¹f), the bodies' 6×6 blocks
    /// of each column and n_c + 2 constraint evaluations — no per-column banded solves.
    pub fn accelerations(
        &self,
        t: f64,
        q: &[f64],
        v: &[f64],
        work: &mut Workspace,
        acc: &mut [f64],
        lambda: &mut [f64],
    ) -> Result<(), String> {
        let nc = self.nc();
        self.forces(t, q, v, &mut work.f, None);
        acc.copy_from_slice(&work.f);
        self.mass_solve(acc);
        if nc == 0 {
            return Ok(());
        }
        // Columns of −M⁻¹Gᵀ, and the constraint terms at a = M⁻¹f.
        lambda.iter_mut().for_each(|l| *l = 0.0);
        let frames = self.frames(q, v);
        self.constraints(q, v, acc, &mut work.r1, None);
        for k in 0..nc {
            let col = &mut work.col;
            col.iter_mut().for_each(|x| *x = 0.0);
            work.unit.iter_mut().for_each(|l| *l = 0.0);
            work.unit[k] = 1.0;
            // −Gᵀ e_k on the bodies (q-dependent), then the tethers' constant part.
            self.add_joint_forces(q, v, &work.unit, col, None);
            self.mass_solver.solve_rigid(self, col);
            for (t, part) in self.ancf.iter().zip(&work.tether_columns[k]) {
                col[t.v..t.v + part.len()].copy_from_slice(part);
            }
            // −G·(−M⁻¹Gᵀe_k), from the part of the constraint acceleration linear in acc alone:
            // as constraints(acc = col) − constraints(acc = 0) it was lost to cancellation
            // against large convective or Baumgarte terms (heavy bodies far from the origin).
            for (j, joint) in self.joints.iter().enumerate() {
                let g = joint.a.acceleration_linear(&frames, col)
                    - joint.b.acceleration_linear(&frames, col);
                for i in 0..3 {
                    work.schur[(3 * j + i, k)] = -g[i];
                }
            }
            work.minv_gt.column_mut(k).copy_from_slice(col);
        }
        // S λ = r1 (the stabilised constraint at a = M⁻¹f); then a = M⁻¹f + (−M⁻¹Gᵀ)λ.
        lambda.copy_from_slice(&work.r1);
        solve_in_place(&mut work.schur, lambda).map_err(|()| {
            "the joint constraints are singular (G M⁻¹ Gᵀ cannot be factored)".to_string()
        })?;
        for (k, lk) in lambda.iter().enumerate() {
            for (i, a) in acc.iter_mut().enumerate() {
                *a += work.minv_gt[(i, k)] * lk;
            }
        }
        Ok(())
    }

    /// A workspace for [`System::accelerations`], with the constant tether part of every
    /// column of −M⁻¹Gᵀ (joint forces at ANCF nodes are unit vectors on the node's position
    /// coordinates, and the tethers' mass blocks are constant).
    pub fn workspace(&self) -> Workspace {
        let nc = self.nc();
        let (q, v) = (&self.initial_q, &self.initial_v);
        let mut unit = vec![0.0; nc];
        let mut col = vec![0.0; self.nv];
        let tether_columns = (0..nc)
            .map(|k| {
                unit.iter_mut().for_each(|l| *l = 0.0);
                unit[k] = 1.0;
                col.iter_mut().for_each(|x| *x = 0.0);
                self.add_joint_forces(q, v, &unit, &mut col, None);
                self.mass_solver.solve_tethers(self, &mut col);
                self.ancf
                    .iter()
                    .map(|t| col[t.v..t.v + 6 * (t.elements + 1)].to_vec())
                    .collect()
            })
            .collect();
        Workspace {
            f: vec![0.0; self.nv],
            acc: vec![0.0; self.nv],
            col,
            unit,
            r0: vec![0.0; nc],
            r1: vec![0.0; nc],
            schur: DMatrix::zeros(nc, nc),
            minv_gt: DMatrix::zeros(self.nv, nc),
            tether_columns,
        }
    }

    /// Kinetic energy ½vᵀMv and potential energy, J: the potential is
    /// [`System::elastic_energy`] plus, with an orbit, [`System::orbit_potential`]. In the
    /// rotating Hill frame v is relative to the frame, and the sum is the Jacobi integral,
    /// conserved by an undamped run without loads; it can be negative. Loads do work that is
    /// not counted.
    pub fn energy(&self, t: f64, q: &[f64], v: &[f64]) -> (f64, f64) {
        let kinetic = self.kinetic_energy(v);
        let mut potential = self.elastic_energy(t, q, v);
        if self.orbit.is_some() {
            potential += self.orbit_potential(q, v);
        }
        (kinetic, potential)
    }

    /// Kinetic energy ½vᵀMv, J (v relative to the Hill frame with an orbit).
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        0.5 * self
            .mass_entries
            .iter()
            .map(|&(i, j, m)| v[i] * m * v[j])
            .sum::<f64>()
    }

    /// The tether's elastic energy alone, J: springs ½k(l − l₀)² when taut and the ANCF
    /// elements' strain energy (no orbital potential), with the reel's natural length at t (s).
    pub fn elastic_energy(&self, t: f64, q: &[f64], v: &[f64]) -> f64 {
        let frames = self.frames(q, v);
        let mut elastic = 0.0;
        for (i, s) in self.springs.iter().enumerate() {
            let l = (s.b.position(&frames, q) - s.a.position(&frames, q)).norm();
            let element = self.spring_element(i, t);
            let stretch = (l - element.rest_length).max(0.0);
            elastic += 0.5 * element.stiffness * stretch * stretch;
        }
        for (it, tether) in self.ancf.iter().enumerate() {
            for k in 0..tether.elements {
                let o = tether.q + 6 * k;
                let e = ElementVector::from_column_slice(&q[o..o + 12]);
                elastic += self.ancf_element(it, k, t).strain_energy(&e);
            }
        }
        elastic
    }

    /// Linear momentum (N·s) and angular momentum about the origin (N·m·s) from the
    /// velocities v, in the frame of the coordinates: the inertial momentum without an orbit;
    /// with `[orbit]` the Hill-frame (relative) momentum, from the velocities relative to the
    /// rotating frame and positions from the frame's origin — not the inertial momentum (which
    /// adds the frame's rotation n ẑ × r and the orbital motion of the origin), and not
    /// conserved even without loads (the field's gradient and the frame's inertial forces act).
    pub fn momentum(&self, q: &[f64], v: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
        let frames = self.frames(q, v);
        let mut p = Vector3::zeros();
        let mut h = Vector3::zeros();
        for (b, fr) in self.bodies.iter().zip(&frames) {
            p += fr.vel * b.mass;
            h += fr.r.cross(&(fr.vel * b.mass)) + fr.rot * (b.inertia * fr.omega);
        }
        for m in &self.point_masses {
            let x = Vector3::new(q[m.q], q[m.q + 1], q[m.q + 2]);
            let xd = Vector3::new(v[m.v], v[m.v + 1], v[m.v + 2]);
            p += xd * m.mass;
            h += x.cross(&xd) * m.mass;
        }
        // ANCF: ∫ρA ṙ dx = Σ_ab m_ab ė_b over position DOFs a (S1 + S3 = 1), and
        // ∫ρA r × ṙ dx = Σ_ab m_ab e_a × ė_b, with m the scalar element mass matrix.
        for t in &self.ancf {
            let m = t.element.mass_matrix_scalar();
            for k in 0..t.elements {
                let vec3 = |x: &[f64], o: usize, i: usize| {
                    Vector3::new(x[o + 3 * i], x[o + 3 * i + 1], x[o + 3 * i + 2])
                };
                for a in 0..4 {
                    let ea = vec3(q, t.q + 6 * k, a);
                    for bb in 0..4 {
                        let eb = vec3(v, t.v + 6 * k, bb);
                        if a == 0 || a == 2 {
                            p += eb * m[(a, bb)];
                        }
                        h += ea.cross(&eb) * m[(a, bb)];
                    }
                }
            }
        }
        (p, h)
    }

    /// Tension read by a probe, N (the axial force of an ANCF cable that carries compression
    /// may be negative). A [`TensionProbe::Joint`] solves for the joint forces at (t, q, v)
    /// ([`System::joint_forces`]; t matters only with loads); read several at one state with
    /// [`System::tensions`].
    pub fn tension(&self, probe: &TensionProbe, t: f64, q: &[f64], v: &[f64]) -> f64 {
        let mut out = [0.0];
        self.tensions(std::slice::from_ref(probe), t, q, v, None, &mut out);
        out[0]
    }

    /// The tensions of `probes` at (q, v) into `out`. Joint probes read `lambda` when given
    /// (the integrator's joint forces at this state), else the joint forces are solved for,
    /// once; NaN where they cannot be.
    pub fn tensions(
        &self,
        probes: &[TensionProbe],
        t: f64,
        q: &[f64],
        v: &[f64],
        lambda: Option<&[f64]>,
        out: &mut [f64],
    ) {
        let joints = probes.iter().any(|p| matches!(p, TensionProbe::Joint(_)));
        let mut cache = self
            .joint_force_work
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let lambda = match lambda {
            Some(l) => l,
            None => {
                let (work, solved) =
                    cache.get_or_insert_with(|| (self.workspace(), vec![0.0; self.nc()]));
                if joints && self.joint_forces(t, q, v, work, solved).is_err() {
                    solved.iter_mut().for_each(|l| *l = f64::NAN);
                }
                solved
            }
        };
        for (probe, out) in probes.iter().zip(out) {
            *out = match *probe {
                TensionProbe::Joint(j) => joint_force_magnitude(lambda, j),
                TensionProbe::Spring(i) => {
                    let frames = self.frames(q, v);
                    let s = &self.springs[i];
                    let d = s.b.position(&frames, q) - s.a.position(&frames, q);
                    let w = s.b.velocity(&frames, v) - s.a.velocity(&frames, v);
                    self.spring_element(i, t)
                        .evaluate(&d, &self.spring_rate(i, t, &d, &w))
                        .tension
                }
                TensionProbe::Ancf {
                    tether,
                    element,
                    xi,
                } => {
                    let c = &self.ancf[tether];
                    let (oq, ov) = (c.q + 6 * element, c.v + 6 * element);
                    let e = ElementVector::from_column_slice(&q[oq..oq + 12]);
                    let ed = ElementVector::from_column_slice(&v[ov..ov + 12]);
                    let ed = self.ancf_rates(tether, element, t, &e, &ed);
                    self.ancf_element(tether, element, t)
                        .axial_force(&e, &ed, xi)
                }
            };
        }
    }

    /// The joint forces λ (length nc, N) at (q, v): those of [`System::accelerations`], the
    /// index-1 system's consistent values. Joint j applies −λ_j at its point a and +λ_j at
    /// its point b.
    pub fn joint_forces(
        &self,
        t: f64,
        q: &[f64],
        v: &[f64],
        work: &mut Workspace,
        lambda: &mut [f64],
    ) -> Result<(), String> {
        let mut acc = std::mem::take(&mut work.acc);
        let result = self.accelerations(t, q, v, work, &mut acc, lambda);
        work.acc = acc;
        result
    }

    /// Angular frequency (rad/s) of the tethered system's fundamental axial mode, estimated as
    /// two bodies on the main tether's spring: √(EA/L₀ · (1/m_c + 1/m_t)), with the masses the
    /// bodies carry (their own, plus any tether end mass; the scenario bodies alone give
    /// 74 rad/s in the Kevlar case against the 68 rad/s of Eq. 26, the paper's tether 12.3
    /// against 12.2). The rate of the slowest elastic motion a user resolves.
    pub fn fundamental_rate(&self) -> f64 {
        let k = self.main_tether_stiffness;
        (k * (1.0 / self.bodies[0].mass + 1.0 / self.bodies[1].mass)).sqrt()
    }

    /// The axial wave-speed and element scale of the stiffest tether element: the largest
    /// eigenfrequency bound ω_max (rad/s) of the tether discretisation, from element-level
    /// stiffness and damping over mass (Gershgorin-type bound), used to propose an RK4 step.
    pub fn stiffest_rate(&self) -> f64 {
        let mut w: f64 = 0.0;
        // The reel-end element at the shortest natural length it can reach, if it reels in.
        let shortest = self
            .reel
            .as_ref()
            .filter(|r| r.payout.iter().any(|p| p.rate < 0.0));
        for (i, s) in self.springs.iter().enumerate() {
            // Lightest point mass at either end (bodies are far heavier).
            let m = [s.a, s.b]
                .iter()
                .filter_map(|p| match p {
                    Point::Node { v, .. } => {
                        self.point_masses.iter().find(|m| m.v == *v).map(|m| m.mass)
                    }
                    Point::Body { body, .. } => Some(self.bodies[*body].mass),
                })
                .fold(f64::INFINITY, f64::min);
            let element = match shortest {
                Some(r) if r.element == ReelElement::Spring(i) => {
                    s.element.with_rest_length(r.min_element())
                }
                _ => s.element,
            };
            let (k, c) = (element.stiffness, element.damping);
            // Two equal masses joined at both sides: ω ≤ 2√(k/m)·… and the damping rate 4c/m.
            w = w.max((4.0 * k / m).sqrt()).max(4.0 * c / m);
        }
        for (it, t) in self.ancf.iter().enumerate() {
            let l = match shortest {
                Some(r) if r.element == ReelElement::Ancf(it) => r.min_element(),
                _ => t.element.length,
            };
            let rho_a = t.element.mass_per_length;
            // Cubic Hermite elements: highest axial element frequency ≈ 2√15·c/l (c = √(EA/ρA));
            // damping rate ≈ 60 ηA/(ρA l²); bending ω ≈ 4√(210·EI/ρA)/l² bound, and its damping
            // rate τω² = 3360 ηI/(ρA l⁴).
            let c = (t.element.ea / rho_a).sqrt();
            let axial = 2.0 * 15f64.sqrt() * c / l;
            let damping = 60.0 * t.element.damping_ea / (rho_a * l * l);
            let bending = 4.0 * (210.0 * t.element.ei / rho_a).sqrt() / (l * l);
            let bending_damping = 3360.0 * t.element.damping_ei / (rho_a * l.powi(4));
            w = w.max(axial).max(damping).max(bending).max(bending_damping);
        }
        w
    }
}

/// Buffers for [`System::accelerations`], made once.
#[derive(Debug, Clone)]
pub struct Workspace {
    f: Vec<f64>,
    acc: Vec<f64>,
    col: Vec<f64>,
    unit: Vec<f64>,
    r0: Vec<f64>,
    r1: Vec<f64>,
    schur: DMatrix<f64>,
    minv_gt: DMatrix<f64>,
    /// Per constraint, per ANCF tether: that tether's (constant) part of −M⁻¹Gᵀe_k.
    tether_columns: Vec<Vec<Vec<f64>>>,
}

impl Workspace {
    /// A scratch buffer of length nv.
    pub fn force_buffer(&mut self) -> &mut [f64] {
        &mut self.f
    }
    /// A scratch buffer of length nc.
    pub fn constraint_buffer(&mut self) -> &mut [f64] {
        &mut self.r0
    }
}

/// M⁻¹ by blocks: bodies (1/m, J⁻¹), point masses, and per ANCF tether a banded Cholesky factor
/// of the scalar (per-component) mass matrix, applied to each of the three components.
#[derive(Debug, Clone, Default)]
struct MassSolver {
    ancf: Vec<BandedCholesky>,
}

impl MassSolver {
    fn new(system: &System) -> Result<MassSolver, String> {
        let mut ancf = Vec::new();
        for t in &system.ancf {
            let n = 2 * (t.elements + 1);
            let me = t.element.mass_matrix_scalar();
            let mut band = BandedCholesky::zeros(n, 3);
            for k in 0..t.elements {
                for i in 0..4 {
                    for j in 0..=i {
                        band.add(2 * k + i, 2 * k + j, me[(i, j)]);
                    }
                }
            }
            band.factor()
                .map_err(|e| format!("ANCF mass matrix: {e}"))?;
            ancf.push(band);
        }
        Ok(MassSolver { ancf })
    }

    fn solve(&self, system: &System, x: &mut [f64]) {
        self.solve_rigid(system, x);
        self.solve_tethers(system, x);
    }

    /// The bodies' and point masses' blocks of M⁻¹ (diagonal and 3×3), in place.
    fn solve_rigid(&self, system: &System, x: &mut [f64]) {
        for b in &system.bodies {
            for i in 0..3 {
                x[b.voff + i] /= b.mass;
            }
            let w = Vector3::new(x[b.voff + 3], x[b.voff + 4], x[b.voff + 5]);
            let a = b.inertia_inv * w;
            x[b.voff + 3..b.voff + 6].copy_from_slice(a.as_slice());
        }
        for p in &system.point_masses {
            for i in 0..3 {
                x[p.v + i] /= p.mass;
            }
        }
    }

    /// The ANCF tethers' banded blocks of M⁻¹, in place.
    fn solve_tethers(&self, system: &System, x: &mut [f64]) {
        for (t, chol) in system.ancf.iter().zip(&self.ancf) {
            // 1-D index 2k + j (j = 0 position, 1 slope) ↔ v index t.v + 6k + 3j + component.
            for comp in 0..3 {
                chol.solve_strided(x, |i| t.v + 3 * i + comp);
            }
        }
    }
}
