//! Rotations by (not necessarily unit) quaternions, and their exact derivatives.
//!
//! A quaternion q = (s, **v**) (scalar first, as stored in the state vector) defines
//!
//! A(q) = (s² − **v**·**v**) I + 2 **v** **v**ᵀ + 2 s ṽ,
//!
//! which is the rotation matrix of q when |q| = 1 and |q|² times it otherwise. The state keeps
//! |q| ≈ 1 by a stabilising term in the kinematics (see [`quaternion_rate`]), and every derivative
//! here is the exact derivative of this polynomial, so Jacobians stay consistent with residuals
//! even while |q| drifts by round-off.

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Matrix4x3, Vector3, Vector4};

/// Skew-symmetric cross-product matrix: `skew(a) * b == a.cross(&b)`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A(q) as defined in the module docs; q = [s, x, y, z].
#[inline]
pub fn rotation_matrix(q: &Vector4<f64>) -> Matrix3<f64> {
    let s = q[0];
    let v = Vector3::new(q[1], q[2], q[3]);
    Matrix3::identity() * (s * s - v.dot(&v)) + v * v.transpose() * 2.0 + skew(&v) * (2.0 * s)
}

/// ∂(A(q) w)/∂q for a fixed vector w (3×4, columns s, x, y, z).
#[inline]
pub fn d_rotate(q: &Vector4<f64>, w: &Vector3<f64>) -> Matrix3x4<f64> {
    let s = q[0];
    let v = Vector3::new(q[1], q[2], q[3]);
    let ds = w * (2.0 * s) + v.cross(w) * 2.0;
    let dv = -(w * v.transpose()) * 2.0
        + Matrix3::identity() * (2.0 * v.dot(w))
        + v * w.transpose() * 2.0
        - skew(w) * (2.0 * s);
    let mut out = Matrix3x4::zeros();
    out.set_column(0, &ds);
    out.fixed_view_mut::<3, 3>(0, 1).copy_from(&dv);
    out
}

/// ∂(A(q)ᵀ w)/∂q for a fixed vector w (3×4).
#[inline]
pub fn d_rotate_transpose(q: &Vector4<f64>, w: &Vector3<f64>) -> Matrix3x4<f64> {
    let s = q[0];
    let v = Vector3::new(q[1], q[2], q[3]);
    let ds = w * (2.0 * s) - v.cross(w) * 2.0;
    let dv = -(w * v.transpose()) * 2.0
        + Matrix3::identity() * (2.0 * v.dot(w))
        + v * w.transpose() * 2.0
        + skew(w) * (2.0 * s);
    let mut out = Matrix3x4::zeros();
    out.set_column(0, &ds);
    out.fixed_view_mut::<3, 3>(0, 1).copy_from(&dv);
    out
}

/// Quaternion kinematics with norm stabilisation, body-frame angular velocity ω:
///
/// q̇ = ½ q ⊗ (0, ω) − κ (|q|² − 1) q.
///
/// The second term (κ in 1/s) pulls |q| back to 1 exponentially (rate 2κ for small drift)
/// without changing the rotation it represents; it vanishes on the exact solution.
#[inline]
pub fn quaternion_rate(q: &Vector4<f64>, omega: &Vector3<f64>, kappa: f64) -> Vector4<f64> {
    let s = q[0];
    let v = Vector3::new(q[1], q[2], q[3]);
    let vdot = (omega * s + v.cross(omega)) * 0.5;
    let drift = kappa * (q.norm_squared() - 1.0);
    Vector4::new(-0.5 * v.dot(omega), vdot.x, vdot.y, vdot.z) - q * drift
}

/// ∂q̇/∂q and ∂q̇/∂ω of [`quaternion_rate`].
#[inline]
pub fn quaternion_rate_jacobians(
    q: &Vector4<f64>,
    omega: &Vector3<f64>,
    kappa: f64,
) -> (Matrix4<f64>, Matrix4x3<f64>) {
    let s = q[0];
    let v = Vector3::new(q[1], q[2], q[3]);
    let mut dq = Matrix4::zeros();
    // ṡ = −½ v·ω ; v̇ = ½ (s ω + v × ω)
    dq.fixed_view_mut::<1, 3>(0, 1)
        .copy_from(&(-0.5 * omega.transpose()));
    dq.fixed_view_mut::<3, 1>(1, 0).copy_from(&(0.5 * omega));
    dq.fixed_view_mut::<3, 3>(1, 1)
        .copy_from(&(-0.5 * skew(omega)));
    let drift = kappa * (q.norm_squared() - 1.0);
    dq -= Matrix4::identity() * drift + q * q.transpose() * (2.0 * kappa);
    let mut dw = Matrix4x3::zeros();
    dw.fixed_view_mut::<1, 3>(0, 0)
        .copy_from(&(-0.5 * v.transpose()));
    dw.fixed_view_mut::<3, 3>(1, 0)
        .copy_from(&((Matrix3::identity() * s + skew(&v)) * 0.5));
    (dq, dw)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_q() -> Vector4<f64> {
        Vector4::new(0.8, 0.3, -0.4, 0.2) // deliberately not of unit norm
    }

    /// Central differences of a vector function of q; step 1e-6 gives ~1e-10 truncation error.
    fn fd<F: Fn(&Vector4<f64>) -> Vector3<f64>>(q: &Vector4<f64>, f: F) -> Matrix3x4<f64> {
        let mut out = Matrix3x4::zeros();
        for k in 0..4 {
            let mut qp = *q;
            let mut qm = *q;
            qp[k] += 1e-6;
            qm[k] -= 1e-6;
            out.set_column(k, &((f(&qp) - f(&qm)) / 2e-6));
        }
        out
    }

    #[test]
    fn rotation_of_unit_quaternion_matches_nalgebra() {
        let q = sample_q().normalize();
        let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        let diff = rotation_matrix(&q) - uq.to_rotation_matrix().matrix();
        assert!(diff.abs().max() < 1e-15, "{diff}");
    }

    #[test]
    fn rotation_derivatives_match_finite_differences() {
        let q = sample_q();
        let w = Vector3::new(0.3, -1.2, 0.7);
        let a = d_rotate(&q, &w) - fd(&q, |q| rotation_matrix(q) * w);
        let b = d_rotate_transpose(&q, &w) - fd(&q, |q| rotation_matrix(q).transpose() * w);
        // A(q)w is quadratic in q: central differences are exact up to round-off (~1e-10).
        assert!(a.abs().max() < 1e-8 && b.abs().max() < 1e-8, "{a}\n{b}");
    }

    #[test]
    fn quaternion_rate_jacobians_match_finite_differences() {
        let q = sample_q();
        let omega = Vector3::new(0.2, -0.5, 0.9);
        let kappa = 3.0;
        let (dq, dw) = quaternion_rate_jacobians(&q, &omega, kappa);
        for k in 0..4 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += 1e-6;
            qm[k] -= 1e-6;
            let col =
                (quaternion_rate(&qp, &omega, kappa) - quaternion_rate(&qm, &omega, kappa)) / 2e-6;
            assert!((col - dq.column(k)).abs().max() < 1e-8);
        }
        for k in 0..3 {
            let mut wp = omega;
            let mut wm = omega;
            wp[k] += 1e-6;
            wm[k] -= 1e-6;
            let col = (quaternion_rate(&q, &wp, kappa) - quaternion_rate(&q, &wm, kappa)) / 2e-6;
            assert!((col - dw.column(k)).abs().max() < 1e-8);
        }
        // On a unit quaternion the rate is tangent to the unit sphere: d|q|²/dt = 2 q·q̇ = 0.
        let qu = q.normalize();
        assert!(qu.dot(&quaternion_rate(&qu, &omega, kappa)).abs() < 1e-15);
    }
}
