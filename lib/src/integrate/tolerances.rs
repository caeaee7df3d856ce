//! The error weights of the error-controlled methods (the implicit ones, DOPRI5 and auto):
//! what rtol, atol_position and atol_velocity of [`SolveOptions`] mean for each unknown of the
//! [`TetherDae`], under either norm ([`ErrorNorm`]). The DAE supplies the structure (its layout,
//! bodies and elements); the policy that weighs them is here.

use super::SolveOptions;
use crate::config::ErrorNorm;
use crate::dae::TetherDae;

/// The weights of the options' norm over every unknown, (atol_i, rtol): with `state`, the
/// per-kind [`absolute_tolerances`] (the algebraic unknowns' at `algebraic_rate`) and the
/// options' rtol; with `motion`, rtol × [`motion_scales`] and rtol 0 (no |y| term).
pub fn error_weights(
    dae: &TetherDae,
    options: &SolveOptions,
    algebraic_rate: f64,
) -> (Vec<f64>, f64) {
    match options.norm {
        ErrorNorm::State => (
            absolute_tolerances(
                dae,
                options.atol_position,
                options.atol_velocity,
                algebraic_rate,
            ),
            options.rtol,
        ),
        ErrorNorm::Motion => (
            motion_scales(dae)
                .iter()
                .map(|s| options.rtol * s)
                .collect(),
            0.0,
        ),
    }
}

/// Per-unknown scales of the [`ErrorNorm::Motion`] norm (weight rtol × scale),
/// derived from the scenario: with L the main tether's natural length and ω₁ the
/// fundamental axial rate ([`crate::system::System::fundamental_rate`]),
/// - body centres L, quaternions 1; body velocities V_b and angular velocities Ω_b, the
///   largest initial speed of a body point (|v| + |ω|·R, R the half-diagonal) and |ω| over
///   the bodies, each at least 1e-3 of ω₁·L and ω₁;
/// - tether nodes (ANCF positions, lumped points) L, slopes 1, node velocities ω₁·L, slope
///   rates ω₁: at ω₁ a displacement δ and a velocity ω₁·δ weigh the same, so motion above the
///   fundamental mode is weighed only by the displacement it causes;
/// - accelerations (Newton test only) ω₁ × their velocity's scale, joint forces the lightest
///   body's mass × ω₁ × V_b.
pub fn motion_scales(dae: &TetherDae) -> Vec<f64> {
    let l = dae.layout;
    let s = &dae.system;
    let length = s.main_tether_length;
    let w1 = s.fundamental_rate();
    let (q0, v0) = s.initial_state();
    let frames = s.frames(&q0, &v0);
    let (mut vb, mut wb) = (1e-3 * w1 * length, 1e-3 * w1);
    for (b, f) in s.bodies.iter().zip(&frames) {
        vb = vb.max(f.vel.norm() + f.omega.norm() * b.half_extents.norm());
        wb = wb.max(f.omega.norm());
    }
    let mut pos = vec![length; l.nq];
    let mut vel = vec![w1 * length; l.nv];
    for b in &s.bodies {
        for k in 3..7 {
            pos[b.qoff + k] = 1.0;
        }
        for k in 0..3 {
            vel[b.voff + k] = vb;
            vel[b.voff + 3 + k] = wb;
        }
    }
    for t in &s.ancf {
        for node in 0..=t.elements {
            for k in 3..6 {
                pos[t.q + 6 * node + k] = 1.0;
                vel[t.v + 6 * node + k] = w1;
            }
        }
    }
    let mut out = pos;
    out.extend_from_slice(&vel);
    if l.constrained {
        out.extend(vel.iter().map(|v| v * w1));
        let m = s
            .bodies
            .iter()
            .map(|b| b.mass)
            .fold(f64::INFINITY, f64::min);
        out.extend(std::iter::repeat_n(m * w1 * vb, l.nc));
    }
    out
}

/// Absolute tolerances per unknown, sized to each kind of unknown: positions `atol_position`
/// (m); ANCF slopes `atol_position / l_e` (dimensionless, l_e the element length);
/// quaternions `atol_position / R_b` (R_b the body's half-diagonal); velocities
/// `atol_velocity` (m/s), slope rates `atol_velocity / l_e`, angular velocities
/// `atol_velocity / R_b`. Algebraic unknowns (accelerations, joint forces) get the
/// tolerances of the velocities they drive scaled by `algebraic_rate` (1/s) — forces by the
/// mass they act on — so that they are controlled only as tightly as their effect on the
/// differential states requires.
pub fn absolute_tolerances(
    dae: &TetherDae,
    atol_position: f64,
    atol_velocity: f64,
    algebraic_rate: f64,
) -> Vec<f64> {
    let l = dae.layout;
    let s = &dae.system;
    let mut pos = vec![atol_position; l.nq];
    let mut vel = vec![atol_velocity; l.nv];
    for b in &s.bodies {
        let r = b.half_extents.norm();
        for k in 3..7 {
            pos[b.qoff + k] = atol_position / r;
        }
        for k in 3..6 {
            vel[b.voff + k] = atol_velocity / r;
        }
    }
    for t in &s.ancf {
        let le = t.element.length;
        for node in 0..=t.elements {
            for k in 3..6 {
                pos[t.q + 6 * node + k] = atol_position / le;
                vel[t.v + 6 * node + k] = atol_velocity / le;
            }
        }
    }
    let mut out = pos;
    out.extend_from_slice(&vel);
    if l.constrained {
        let acc: Vec<f64> = vel.iter().map(|v| v * algebraic_rate).collect();
        out.extend_from_slice(&acc);
        // Joint force tolerance: the acceleration tolerance times the lightest body mass.
        let m = s
            .bodies
            .iter()
            .map(|b| b.mass)
            .fold(f64::INFINITY, f64::min);
        out.extend(std::iter::repeat_n(
            atol_velocity * algebraic_rate * m,
            l.nc,
        ));
    }
    out
}
