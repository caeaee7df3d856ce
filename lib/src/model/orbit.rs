//! Relative orbital motion: the field a mass point feels in the rotating Hill frame of a
//! circular reference orbit (physics only, no assembly).
//!
//! # Frame
//! The Hill (LVLH) frame has its origin on a circular orbit of radius R₀ about a central body
//! of gravitational parameter μ, mean motion n = √(μ/R₀³); x̂ points radially outward, ŷ along
//! the track, ẑ along the orbit normal; it rotates at n about ẑ. A point at **r** (relative, m)
//! with velocity **v** relative to the frame has the acceleration
//!
//! ```text
//!   r̈ = g(r) + n²(x, y, 0) − 2n ẑ × v  (+ applied forces / m)
//! ```
//!
//! with g the differential gravity: the gravity at R₀x̂ + r minus the frame origin's inertial
//! acceleration −n²R₀x̂ = −μx̂/R₀²:
//!
//! - exact: g = −μ(R₀x̂ + r)/ρ³ + μx̂/R₀², ρ = |R₀x̂ + r|, computed without cancellation in
//!   Battin's form g = −(μ/ρ³)[r − R₀x̂·s(3 + 3s + s²)/(1 + (1 + s)^{3/2})] with
//!   s = (2R₀x + |r|²)/R₀² (so ρ² = R₀²(1 + s));
//! - linear (Clohessy–Wiltshire): g = n²(2x, −y, −z), so that the field with the centrifugal
//!   term is n²(3x, 0, −z): ẍ − 2nẏ − 3n²x = 0, ÿ + 2nẋ = 0, z̈ + n²z = 0.
//!
//! # Potential (the Jacobi integral)
//! The field is −∇Φ with Φ = U(r) − ½n²(x² + y²), U the differential gravity's potential:
//! exact U = μ/R₀ − μ/ρ − μx/R₀² = (μ/R₀)[|r|²/(2R₀²) − s²(w + 2)/(2w(1 + w)²)], w = √(1 + s)
//! (both terms of second order: no first-order cancellation), linear U = ½n²(−2x² + y² + z²).
//! The Coriolis force does no work, so ½|v|² + Φ is conserved per unit mass.
//!
//! # Gravity-gradient torque
//! On a rigid body of inertia J (body frame) whose centre is at **r**, with **u** = Aᵀ(R₀x̂ + r)
//! (the body's position from the central body's centre, body frame): T = 3μ/|u|⁵ · u × (J u)
//! (exact), or T = 3n² x̂_b × (J x̂_b) with x̂_b = Aᵀx̂ (linear field). Their potentials (up to
//! the term −μ tr J/(2|u|³), constant under rotation; MacCullagh's formula) are
//! +(3μ/(2|u|⁵)) uᵀJu and +(3/2)n² x̂_bᵀJx̂_b: least when the axis of least inertia is radial,
//! the stable gravity-gradient attitude. The torque is u × ∂V/∂u. (In the exact
//! field the potential's dependence on |u| is a force of relative size |J|/(m R₀²) ≈ 1e-14 on the
//! translation, not applied.)

use nalgebra::{Matrix3, Vector3};

use crate::config::{GravityModel, OrbitConfig};
use crate::math::rotation::skew;

/// The field of a circular reference orbit in its Hill frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitField {
    /// Gravitational parameter μ, m³/s².
    pub mu: f64,
    /// Reference orbit radius R₀, m.
    pub radius: f64,
    /// Mean motion n = √(μ/R₀³), rad/s.
    pub n: f64,
    /// Exact differential gravity or its linearisation.
    pub gravity: GravityModel,
}

/// The field at a point and its derivatives (per unit mass).
#[derive(Debug, Clone, Copy)]
pub struct FieldValue {
    /// Acceleration (gravity, centrifugal and Coriolis), m/s².
    pub acceleration: Vector3<f64>,
    /// ∂acceleration/∂r, 1/s².
    pub d_position: Matrix3<f64>,
    /// ∂acceleration/∂v, 1/s (the constant Coriolis matrix).
    pub d_velocity: Matrix3<f64>,
}

impl OrbitField {
    /// The field of a validated `[orbit]` table.
    pub fn new(config: &OrbitConfig) -> OrbitField {
        OrbitField {
            mu: config.mu,
            radius: config.radius,
            n: (config.mu / config.radius.powi(3)).sqrt(),
            gravity: config.gravity,
        }
    }

    /// Differential gravity g(r) and ∂g/∂r.
    pub fn gravity(&self, r: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let n2 = self.n * self.n;
        match self.gravity {
            GravityModel::Linear => (
                Vector3::new(2.0 * r.x, -r.y, -r.z) * n2,
                Matrix3::from_diagonal(&Vector3::new(2.0, -1.0, -1.0)) * n2,
            ),
            GravityModel::Exact => {
                let r0 = self.radius;
                let s = (2.0 * r.x + r.norm_squared() / r0) / r0;
                let w3 = (1.0 + s).powf(1.5);
                let rho = Vector3::new(r0 + r.x, r.y, r.z);
                let rho2 = r0 * r0 * (1.0 + s);
                let k = self.mu / (rho2 * rho2.sqrt());
                let f = s * (3.0 + s * (3.0 + s)) / (1.0 + w3);
                let g = -(r - Vector3::x() * (r0 * f)) * k;
                let dg = (rho * rho.transpose() * (3.0 / rho2) - Matrix3::identity()) * k;
                (g, dg)
            }
        }
    }

    /// Potential U of the differential gravity per unit mass, J/kg (zero at r = 0).
    pub fn gravity_potential(&self, r: &Vector3<f64>) -> f64 {
        let n2 = self.n * self.n;
        match self.gravity {
            GravityModel::Linear => 0.5 * n2 * (-2.0 * r.x * r.x + r.y * r.y + r.z * r.z),
            GravityModel::Exact => {
                let r0 = self.radius;
                let s = (2.0 * r.x + r.norm_squared() / r0) / r0;
                let w = (1.0 + s).sqrt();
                self.mu / r0
                    * (r.norm_squared() / (2.0 * r0 * r0)
                        - s * s * (w + 2.0) / (2.0 * w * (1.0 + w) * (1.0 + w)))
            }
        }
    }

    /// The whole field at (r, v): gravity, centrifugal n²(x, y, 0), Coriolis −2n ẑ×v.
    pub fn at(&self, r: &Vector3<f64>, v: &Vector3<f64>) -> FieldValue {
        let n = self.n;
        let (g, dg) = self.gravity(r);
        let centrifugal = Vector3::new(r.x, r.y, 0.0) * (n * n);
        let coriolis = Vector3::new(2.0 * n * v.y, -2.0 * n * v.x, 0.0);
        FieldValue {
            acceleration: g + centrifugal + coriolis,
            d_position: dg + Matrix3::from_diagonal(&Vector3::new(n * n, n * n, 0.0)),
            d_velocity: self.coriolis_matrix(),
        }
    }

    /// The Coriolis matrix C with −2n ẑ×v = C v.
    pub fn coriolis_matrix(&self) -> Matrix3<f64> {
        let n = self.n;
        Matrix3::new(0.0, 2.0 * n, 0.0, -2.0 * n, 0.0, 0.0, 0.0, 0.0, 0.0)
    }

    /// Potential Φ = U − ½n²(x² + y²) per unit mass of the whole (conservative part of the)
    /// field, J/kg.
    pub fn potential(&self, r: &Vector3<f64>) -> f64 {
        self.gravity_potential(r) - 0.5 * self.n * self.n * (r.x * r.x + r.y * r.y)
    }

    /// The direction vector the gravity-gradient torque is written in, in the Hill frame, for a
    /// body at r: R₀x̂ + r (exact) or x̂ (linear).
    pub fn gradient_direction(&self, r: &Vector3<f64>) -> Vector3<f64> {
        match self.gravity {
            GravityModel::Exact => Vector3::new(self.radius + r.x, r.y, r.z),
            GravityModel::Linear => Vector3::x(),
        }
    }

    /// Gravity-gradient torque (body frame, N·m) on inertia `j` for u = Aᵀ·[`gradient_direction`]
    /// (body frame), and ∂T/∂u.
    pub fn gradient_torque(
        &self,
        j: &Matrix3<f64>,
        u: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let ju = j * u;
        let cross = u.cross(&ju);
        let dcross = skew(u) * j - skew(&ju);
        match self.gravity {
            GravityModel::Linear => {
                let k = 3.0 * self.n * self.n;
                (cross * k, dcross * k)
            }
            GravityModel::Exact => {
                let u2 = u.norm_squared();
                let k = 3.0 * self.mu / (u2 * u2 * u2.sqrt());
                (
                    cross * k,
                    dcross * k - cross * u.transpose() * (5.0 * k / u2),
                )
            }
        }
    }

    /// Potential of the gravity-gradient torque (J, without its constant part), u as in
    /// [`OrbitField::gradient_torque`].
    pub fn gradient_potential(&self, j: &Matrix3<f64>, u: &Vector3<f64>) -> f64 {
        let quad = u.dot(&(j * u));
        match self.gravity {
            GravityModel::Linear => 1.5 * self.n * self.n * quad,
            GravityModel::Exact => {
                let u2 = u.norm_squared();
                1.5 * self.mu / (u2 * u2 * u2.sqrt()) * quad
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(gravity: GravityModel) -> OrbitField {
        let (mu, radius) = (3.986004418e14, 6378137.0 + 500e3);
        OrbitField {
            mu,
            radius,
            n: (mu / f64::powi(radius, 3)).sqrt(),
            gravity,
        }
    }

    fn fd_gradient(f: impl Fn(&Vector3<f64>) -> f64, r: &Vector3<f64>, h: f64) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let (mut a, mut b) = (*r, *r);
            a[i] += h;
            b[i] -= h;
            (f(&a) - f(&b)) / (2.0 * h)
        })
    }

    #[test]
    fn the_field_is_minus_the_gradient_of_its_potential() {
        for gravity in [GravityModel::Exact, GravityModel::Linear] {
            let f = field(gravity);
            let r = Vector3::new(1200.0, -800.0, 300.0);
            let a = f.at(&r, &Vector3::zeros()).acceleration;
            let grad = fd_gradient(|x| f.potential(x), &r, 1.0);
            // Central differences of a quadratic-scale potential: error ~ h²·|∇³Φ| ≪ 1e-9 |a|.
            assert!(
                (a + grad).norm() < 1e-8 * a.norm(),
                "{gravity:?}: {a} vs {grad}"
            );
        }
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        for gravity in [GravityModel::Exact, GravityModel::Linear] {
            let f = field(gravity);
            let r = Vector3::new(1200.0, -800.0, 300.0);
            let d = f.at(&r, &Vector3::zeros()).d_position;
            for i in 0..3 {
                let (mut a, mut b) = (r, r);
                a[i] += 1.0;
                b[i] -= 1.0;
                let col = (f.at(&a, &Vector3::zeros()).acceleration
                    - f.at(&b, &Vector3::zeros()).acceleration)
                    / 2.0;
                assert!(
                    (col - d.column(i)).norm() < 1e-9 * d.norm(),
                    "{gravity:?} {i}"
                );
            }
        }
    }

    #[test]
    fn the_exact_field_approaches_the_linear_one_and_keeps_its_digits() {
        let (e, l) = (field(GravityModel::Exact), field(GravityModel::Linear));
        for x in [1e-3, 1.0, 1e3] {
            let r = Vector3::new(x, 0.7 * x, -0.4 * x);
            let (ge, _) = e.gravity(&r);
            let (gl, _) = l.gravity(&r);
            // Difference is second order: |ge − gl| ~ n²|r|²/R₀ (within a factor 5).
            let bound = 5.0 * e.n * e.n * r.norm_squared() / e.radius;
            assert!(
                (ge - gl).norm() <= bound.max(1e-22),
                "{x}: {}",
                (ge - gl).norm()
            );
            let (ue, ul) = (e.gravity_potential(&r), l.gravity_potential(&r));
            assert!((ue - ul).abs() <= bound * r.norm(), "{x}: {ue} {ul}");
        }
    }

    #[test]
    fn the_gradient_torque_derivative_matches_finite_differences() {
        let j = Matrix3::new(3.0, 0.2, 0.1, 0.2, 5.0, -0.3, 0.1, -0.3, 4.0);
        for gravity in [GravityModel::Exact, GravityModel::Linear] {
            let f = field(gravity);
            let u = match gravity {
                GravityModel::Exact => Vector3::new(6.8e6, 1e4, -3e3),
                GravityModel::Linear => Vector3::new(0.8, 0.5, 0.33),
            };
            let (t, d) = f.gradient_torque(&j, &u);
            let h = 1e-6 * u.norm();
            for i in 0..3 {
                let (mut a, mut b) = (u, u);
                a[i] += h;
                b[i] -= h;
                let col = (f.gradient_torque(&j, &a).0 - f.gradient_torque(&j, &b).0) / (2.0 * h);
                assert!(
                    (col - d.column(i)).norm() < 1e-6 * d.norm(),
                    "{gravity:?} {i}"
                );
            }
            // Torque = u × ∂V/∂u (a rotation δθ of the body turns u by −δθ × u, so
            // δV = −δθ·(u × ∇V) and T = −∂V/∂θ).
            let grad = fd_gradient(|x| f.gradient_potential(&j, x), &u, h);
            let expected = u.cross(&grad);
            assert!(
                (t - expected).norm() < 1e-6 * t.norm(),
                "{gravity:?}: {t} vs {expected}"
            );
        }
    }
}
