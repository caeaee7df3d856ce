//! Material points where tether elements and joints attach: a point fixed on a rigid body, or a
//! tether node's position. Everything an element or a joint needs of a point — position,
//! velocity, acceleration, where an applied force goes, and the Jacobians of all of these — is
//! here, so springs and joints are written once for every combination of ends.
//!
//! For a point at body-frame offset **u** on body b (centre **r**, rotation A, body angular
//! velocity **ω**, angular acceleration **α**):
//!
//! - **p** = **r** + A**u**,  **ṗ** = **v** + A(**ω**×**u**) = B·[**v**; **ω**] with B = [I, −Aũ],
//! - **p̈** = **a** + A(**α**×**u**) + A(**ω**×(**ω**×**u**)) (the last term is the convective
//!   acceleration **c**),
//! - a force **F** applied at the point contributes Bᵀ**F** = [**F**; **u**×(Aᵀ**F**)] to the
//!   body's generalised force (force, and torque in the body frame).

use nalgebra::{Matrix3, Matrix3x4, Vector3, Vector4};

use crate::math::rotation::{d_rotate, d_rotate_transpose, rotation_matrix, skew};
use crate::math::sparse::Sink;

/// A point of the system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Point {
    /// A point fixed on rigid body `body` at `local` (body frame, m).
    Body {
        /// Body index (0 chaser, 1 target).
        body: usize,
        /// Offset from the centre of mass in the body frame, m.
        local: Vector3<f64>,
    },
    /// The position coordinates of a node: q[q..q+3], velocities v[v..v+3].
    Node {
        /// Offset in the position vector.
        q: usize,
        /// Offset in the velocity vector.
        v: usize,
    },
}

/// A rigid body's kinematic state, evaluated once per residual evaluation.
#[derive(Debug, Clone, Copy)]
pub struct BodyFrame {
    /// Offset of [r, quaternion] in q.
    pub qoff: usize,
    /// Offset of [v, ω] in v.
    pub voff: usize,
    /// Quaternion [s, x, y, z].
    pub quat: Vector4<f64>,
    /// A(quat).
    pub rot: Matrix3<f64>,
    /// Centre of mass, m.
    pub r: Vector3<f64>,
    /// Centre-of-mass velocity, m/s.
    pub vel: Vector3<f64>,
    /// Body-frame angular velocity, rad/s.
    pub omega: Vector3<f64>,
}

impl BodyFrame {
    /// Reads a body's state from q and v.
    pub fn new(qoff: usize, voff: usize, q: &[f64], v: &[f64]) -> BodyFrame {
        let quat = Vector4::new(q[qoff + 3], q[qoff + 4], q[qoff + 5], q[qoff + 6]);
        BodyFrame {
            qoff,
            voff,
            quat,
            rot: rotation_matrix(&quat),
            r: Vector3::new(q[qoff], q[qoff + 1], q[qoff + 2]),
            vel: Vector3::new(v[voff], v[voff + 1], v[voff + 2]),
            omega: Vector3::new(v[voff + 3], v[voff + 4], v[voff + 5]),
        }
    }
}

/// A 3-row Jacobian made of at most two blocks, each 3×`width` at column `off`.
#[derive(Debug, Clone, Copy)]
pub struct Jac3 {
    /// Number of blocks in use (0 to 2).
    pub n: usize,
    /// Column offsets.
    pub off: [usize; 2],
    /// Block widths (3 or 4).
    pub width: [usize; 2],
    /// The blocks (only the first `width` columns are used).
    pub block: [Matrix3x4<f64>; 2],
}

fn m3(m: Matrix3<f64>) -> Matrix3x4<f64> {
    let mut out = Matrix3x4::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&m);
    out
}

impl Jac3 {
    const EMPTY: Jac3 = Jac3 {
        n: 0,
        off: [0; 2],
        width: [0; 2],
        block: [Matrix3x4::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); 2],
    };

    fn one(off: usize, width: usize, block: Matrix3x4<f64>) -> Jac3 {
        Jac3 {
            n: 1,
            off: [off, 0],
            width: [width, 0],
            block: [block, Matrix3x4::zeros()],
        }
    }

    fn two(
        o0: usize,
        w0: usize,
        b0: Matrix3x4<f64>,
        o1: usize,
        w1: usize,
        b1: Matrix3x4<f64>,
    ) -> Jac3 {
        Jac3 {
            n: 2,
            off: [o0, o1],
            width: [w0, w1],
            block: [b0, b1],
        }
    }

    /// Adds `left · J` (3 rows) at rows `row`, columns `col_base + off`.
    #[inline]
    pub fn add_left(&self, sink: &mut Sink, row: usize, left: &Matrix3<f64>, col_base: usize) {
        for k in 0..self.n {
            sink.add3xw(
                row,
                col_base + self.off[k],
                &(left * self.block[k]),
                self.width[k],
            );
        }
    }

    /// Adds `Jᵀ · mid · cols` at rows `row_base + off` (this Jacobian must have 3-wide blocks,
    /// as a velocity Jacobian B has), columns of `cols` shifted by `col_base`.
    #[inline]
    pub fn add_transposed_product(
        &self,
        sink: &mut Sink,
        row_base: usize,
        mid: &Matrix3<f64>,
        cols: &Jac3,
        col_base: usize,
    ) {
        for i in 0..self.n {
            debug_assert_eq!(self.width[i], 3);
            let bt = self.block[i].fixed_view::<3, 3>(0, 0).transpose() * mid;
            for j in 0..cols.n {
                sink.add3xw(
                    row_base + self.off[i],
                    col_base + cols.off[j],
                    &(bt * cols.block[j]),
                    cols.width[j],
                );
            }
        }
    }

    /// Adds `Jᵀ · mid` (3 columns at `col`) at rows `row_base + off`.
    #[inline]
    pub fn add_transposed(&self, sink: &mut Sink, row_base: usize, mid: &Matrix3<f64>, col: usize) {
        for i in 0..self.n {
            let bt = self.block[i].fixed_view::<3, 3>(0, 0).transpose() * mid;
            sink.add3(row_base + self.off[i], col, &bt);
        }
    }
}

impl Point {
    /// Position, m.
    #[inline]
    pub fn position(&self, frames: &[BodyFrame], q: &[f64]) -> Vector3<f64> {
        match *self {
            Point::Body { body, local } => frames[body].r + frames[body].rot * local,
            Point::Node { q: o, .. } => Vector3::new(q[o], q[o + 1], q[o + 2]),
        }
    }

    /// Velocity, m/s.
    #[inline]
    pub fn velocity(&self, frames: &[BodyFrame], v: &[f64]) -> Vector3<f64> {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                f.vel + f.rot * f.omega.cross(&local)
            }
            Point::Node { v: o, .. } => Vector3::new(v[o], v[o + 1], v[o + 2]),
        }
    }

    /// B·a: the point's acceleration from the generalised accelerations, without the convective
    /// part.
    #[inline]
    pub fn acceleration_linear(&self, frames: &[BodyFrame], acc: &[f64]) -> Vector3<f64> {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                let o = f.voff;
                let a = Vector3::new(acc[o], acc[o + 1], acc[o + 2]);
                let alpha = Vector3::new(acc[o + 3], acc[o + 4], acc[o + 5]);
                a + f.rot * alpha.cross(&local)
            }
            Point::Node { v: o, .. } => Vector3::new(acc[o], acc[o + 1], acc[o + 2]),
        }
    }

    /// Convective acceleration A(ω×(ω×u)) (zero for a node).
    #[inline]
    pub fn convective_acceleration(&self, frames: &[BodyFrame]) -> Vector3<f64> {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                f.rot * f.omega.cross(&f.omega.cross(&local))
            }
            Point::Node { .. } => Vector3::zeros(),
        }
    }

    /// Adds Bᵀ·force to the generalised force vector `out` (indexed like v).
    #[inline]
    pub fn apply_force(&self, frames: &[BodyFrame], force: &Vector3<f64>, out: &mut [f64]) {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                let torque = local.cross(&(f.rot.transpose() * force));
                for k in 0..3 {
                    out[f.voff + k] += force[k];
                    out[f.voff + 3 + k] += torque[k];
                }
            }
            Point::Node { v: o, .. } => {
                for k in 0..3 {
                    out[o + k] += force[k];
                }
            }
        }
    }

    /// ∂p/∂q.
    pub fn position_jacobian(&self, frames: &[BodyFrame]) -> Jac3 {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                Jac3::two(
                    f.qoff,
                    3,
                    m3(Matrix3::identity()),
                    f.qoff + 3,
                    4,
                    d_rotate(&f.quat, &local),
                )
            }
            Point::Node { q, .. } => Jac3::one(q, 3, m3(Matrix3::identity())),
        }
    }

    /// ∂ṗ/∂q (velocity held fixed).
    pub fn velocity_jacobian_q(&self, frames: &[BodyFrame]) -> Jac3 {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                Jac3::one(f.qoff + 3, 4, d_rotate(&f.quat, &f.omega.cross(&local)))
            }
            Point::Node { .. } => Jac3::EMPTY,
        }
    }

    /// B = ∂ṗ/∂v.
    pub fn velocity_jacobian_v(&self, frames: &[BodyFrame]) -> Jac3 {
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                Jac3::two(
                    f.voff,
                    3,
                    m3(Matrix3::identity()),
                    f.voff + 3,
                    3,
                    m3(-f.rot * skew(&local)),
                )
            }
            Point::Node { v, .. } => Jac3::one(v, 3, m3(Matrix3::identity())),
        }
    }

    /// Adds ∂(Bᵀ F)/∂q for fixed F (nonzero only for a body point: torque u × AᵀF depends on
    /// the orientation) at rows `row_base + v-offset`, columns `col_base + q-offset`.
    #[inline]
    pub fn add_force_map_derivative(
        &self,
        frames: &[BodyFrame],
        force: &Vector3<f64>,
        sink: &mut Sink,
        row_base: usize,
        col_base: usize,
    ) {
        if let Point::Body { body, local } = *self {
            let f = &frames[body];
            let block = skew(&local) * d_rotate_transpose(&f.quat, force);
            sink.add3xw(row_base + f.voff + 3, col_base + f.qoff + 3, &block, 4);
        }
    }

    /// Jacobians of the stabilised acceleration-level joint term
    /// p̈ + 2ω_b ṗ + ω_b² p (with p̈ = B a + c) with respect to q, v and a, scaled by `sign`,
    /// added at constraint rows `row` and the given column bases.
    #[allow(clippy::too_many_arguments)]
    pub fn add_constraint_jacobian(
        &self,
        frames: &[BodyFrame],
        acc: &[f64],
        baumgarte: f64,
        sign: f64,
        sink: &mut Sink,
        row: usize,
        (qcol, vcol, acol): (usize, usize, usize),
    ) {
        let wb = baumgarte;
        match *self {
            Point::Body { body, local } => {
                let f = &frames[body];
                let o = f.voff;
                let alpha = Vector3::new(acc[o + 3], acc[o + 4], acc[o + 5]);
                let w = f.omega;
                // Linear in the vector it rotates: one d_rotate for all position dependence.
                let rotated = alpha.cross(&local)
                    + w.cross(&w.cross(&local))
                    + w.cross(&local) * (2.0 * wb)
                    + local * (wb * wb);
                sink.add3(
                    row,
                    qcol + f.qoff,
                    &(Matrix3::identity() * (sign * wb * wb)),
                );
                sink.add3xw(
                    row,
                    qcol + f.qoff + 3,
                    &(d_rotate(&f.quat, &rotated) * sign),
                    4,
                );
                sink.add3(row, vcol + o, &(Matrix3::identity() * (sign * 2.0 * wb)));
                let dc_dw = f.rot
                    * (Matrix3::identity() * w.dot(&local) + w * local.transpose()
                        - local * w.transpose() * 2.0);
                sink.add3(
                    row,
                    vcol + o + 3,
                    &((dc_dw - f.rot * skew(&local) * (2.0 * wb)) * sign),
                );
                sink.add3(row, acol + o, &(Matrix3::identity() * sign));
                sink.add3(row, acol + o + 3, &(-f.rot * skew(&local) * sign));
            }
            Point::Node { q, v } => {
                sink.add3(row, qcol + q, &(Matrix3::identity() * (sign * wb * wb)));
                sink.add3(row, vcol + v, &(Matrix3::identity() * (sign * 2.0 * wb)));
                sink.add3(row, acol + v, &(Matrix3::identity() * sign));
            }
        }
    }
}
