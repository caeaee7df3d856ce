//! External loads on the rigid bodies (effectors): a force through the body's centre of mass
//! and a torque, computed from (t, state), with their analytic Jacobian.
//!
//! A [`Load`] adds to the generalised force of its body: the force (system frame: the Hill frame
//! with an `[orbit]`, else the inertial frame) to the body's linear block, the torque (body
//! frame) to its rotational block. A load that depends on the state writes its derivatives into
//! the Jacobian sink; like every assembly routine it must make the same writes at every (t,
//! state) (zeros included: the pattern is recorded once, at t = 0 and the initial state).

use std::fmt::Debug;

use nalgebra::{Matrix3, Vector3};

use super::point::BodyFrame;
use super::JacobianColumns;
use crate::config::{AtmosphereConfig, DragConfig, LoadFrame, ThrustConfig};
use crate::math::rotation::{d_rotate, d_rotate_transpose};
use crate::math::sparse::Sink;
use crate::model::orbit::OrbitField;

/// A force and a torque on one body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Force through the centre of mass, system frame, N.
    pub force: Vector3<f64>,
    /// Torque, body frame, N·m.
    pub torque: Vector3<f64>,
}

/// An external load on a rigid body (Basilisk's dynamic effector, Chrono's load).
pub trait Load: Debug + Send + Sync {
    /// The body it acts on (0 chaser, 1 target).
    fn body(&self) -> usize;

    /// The wrench at time `t` (s) with the body in state `frame`.
    fn wrench(&self, t: f64, frame: &BodyFrame) -> Wrench;

    /// Adds ∂(force, torque)/∂(q, v) of the body's generalised force at rows `cols.row +
    /// frame.voff`, columns `cols.q + …` and `cols.v + …`. The default writes nothing: a load
    /// independent of the state.
    fn add_jacobian(&self, _t: f64, _frame: &BodyFrame, _sink: &mut Sink, _cols: JacobianColumns) {}

    /// Times (s) where the load is not smooth (a schedule's ramp ends: its third derivative
    /// jumps there) or where it begins to act at all. Every integrator steps to each of them, so
    /// that no step passes over a load that is on only between two of its evaluations (a burn
    /// shorter than a step). The default: none, a load smooth in time.
    fn breakpoints(&self) -> Vec<f64> {
        Vec::new()
    }
}

/// The commands a controller gave during a run, each held from its time (s) until the next: written
/// between steps by the run ([`crate::solve::solve_system_controlled`]) while the integrator
/// reads them through a shared reference. The updates are stops every integrator steps to, so
/// no step spans a change. A clone is a copy (not a view) of the commands so far.
#[derive(Debug)]
pub struct CommandLog<T>(std::sync::RwLock<Vec<(f64, T)>>);

impl<T> Default for CommandLog<T> {
    fn default() -> Self {
        CommandLog(Default::default())
    }
}

impl<T: Copy> Clone for CommandLog<T> {
    fn clone(&self) -> Self {
        CommandLog(std::sync::RwLock::new(self.read().clone()))
    }
}

impl<T: Copy> CommandLog<T> {
    fn read(&self) -> std::sync::RwLockReadGuard<'_, Vec<(f64, T)>> {
        self.0.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, Vec<(f64, T)>> {
        self.0.write().unwrap_or_else(|e| e.into_inner())
    }

    /// The command in force at t and its time: the last given at or before t.
    pub fn at(&self, t: f64) -> Option<(f64, T)> {
        let log = self.read();
        let k = log.partition_point(|(tk, _)| *tk <= t);
        k.checked_sub(1).map(|k| log[k])
    }

    /// Appends a command given at t; one earlier than the last is a programmer error.
    pub fn push(&self, t: f64, command: T) {
        let mut log = self.write();
        assert!(
            log.last().is_none_or(|(tk, _)| *tk <= t),
            "commands must come in time order"
        );
        log.push((t, command));
    }

    /// Appends the commands of `source` beyond this log's length (a copy of the same run's log
    /// catching up with it, [`crate::system::System::follow_commands`]).
    pub fn catch_up(&self, source: &CommandLog<T>) {
        if std::ptr::eq(self, source) {
            return;
        }
        let from = source.read();
        let mut log = self.write();
        if from.len() > log.len() {
            let n = log.len();
            log.extend_from_slice(&from[n..]);
        }
    }

    /// Forgets the commands after t, and at t all but the first (a run that starts again at
    /// t: its first command, at t, follows the first one there, a restart's state).
    pub fn keep_until(&self, t: f64) {
        let mut log = self.write();
        let keep = log.partition_point(|(tk, _)| *tk < t);
        let at_t = usize::from(log.get(keep).is_some_and(|(tk, _)| *tk == t));
        log.truncate(keep + at_t);
    }
}

/// A force on a body (system frame, through its centre of mass) and a torque (body frame) that
/// a controller holds from each of its updates to the next ([`crate::control`]): each zero
/// before its first command.
#[derive(Debug, Default)]
pub struct HeldForce {
    /// The body it acts on.
    pub body: usize,
    /// The forces commanded, N.
    pub forces: CommandLog<Vector3<f64>>,
    /// The torques commanded, N·m.
    pub torques: CommandLog<Vector3<f64>>,
}

impl Load for HeldForce {
    fn body(&self) -> usize {
        self.body
    }

    fn wrench(&self, t: f64, _frame: &BodyFrame) -> Wrench {
        Wrench {
            force: self.forces.at(t).map_or(Vector3::zeros(), |(_, f)| f),
            torque: self.torques.at(t).map_or(Vector3::zeros(), |(_, m)| m),
        }
    }
}

/// A smooth on–off switch: 0 before `start`, up to 1 over `ramp` s, 1 until
/// `start + duration − ramp`, down to 0 over `ramp` s. Each ramp is the quintic smoothstep
/// 10τ³ − 15τ⁴ + 6τ⁵, so the profile is C² (value, rate and its rate continuous): the implicit
/// integrators' error control sees a smooth force and never steps across a jump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Start of the ramp up, s.
    pub start: f64,
    /// From the start of the ramp up to the end of the ramp down, s (may be ∞).
    pub duration: f64,
    /// Length of each ramp, s (> 0, 2·ramp ≤ duration).
    pub ramp: f64,
}

/// The quintic smoothstep on τ ∈ [0, 1], clamped outside.
fn smoothstep(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

impl Schedule {
    /// The ramps' ends: start, start + ramp, and with a finite duration
    /// start + duration − ramp and start + duration (the factor is a polynomial between them).
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut t = vec![self.start, self.start + self.ramp];
        if self.duration.is_finite() {
            t.extend([
                self.start + self.duration - self.ramp,
                self.start + self.duration,
            ]);
        }
        t
    }

    /// ∫ factor dt from −∞ to t, s: the ramp up contributes ramp·(2.5τ⁴ − 3τ⁵ + τ⁶) (the
    /// smoothstep's integral, ½·ramp over the whole ramp), the plateau its length, the ramp down
    /// the mirror image; a finite schedule's whole integral is duration − ramp.
    pub fn integral(&self, t: f64) -> f64 {
        // ∫₀^τ smoothstep.
        let ramp_integral = |tau: f64| {
            let u = tau.clamp(0.0, 1.0);
            u.powi(4) * (2.5 + u * (-3.0 + u)) + (tau - 1.0).max(0.0)
        };
        let up = self.ramp * ramp_integral((t - self.start) / self.ramp);
        if self.duration.is_finite() {
            // The factor is up(t)·down(t) and the two ramps do not overlap (2·ramp ≤
            // duration): the integral is that of the ramp up, less what the ramp down removes.
            let down_start = self.start + self.duration - self.ramp;
            up - self.ramp * ramp_integral((t - down_start) / self.ramp)
        } else {
            up
        }
    }

    /// The factor in [0, 1] at time t.
    pub fn factor(&self, t: f64) -> f64 {
        let up = smoothstep((t - self.start) / self.ramp);
        if self.duration.is_finite() {
            up * smoothstep((self.start + self.duration - t) / self.ramp)
        } else {
            up
        }
    }
}

/// A scheduled thrust: constant force and torque in the body frame or the system frame (the
/// orbit's Hill frame, or the inertial frame without an orbit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thrust {
    /// Body index.
    pub body: usize,
    /// Force, N, in `frame`.
    pub force: Vector3<f64>,
    /// Torque, N·m, in `frame`.
    pub torque: Vector3<f64>,
    /// Frame of force and torque.
    pub frame: LoadFrame,
    /// When it acts.
    pub schedule: Schedule,
}

impl Thrust {
    /// A thrust on `body` from its validated configuration.
    pub fn new(body: usize, config: &ThrustConfig) -> Thrust {
        Thrust {
            body,
            force: config.force,
            torque: config.torque,
            frame: config.frame,
            schedule: Schedule {
                start: config.start,
                duration: config.duration,
                ramp: config.ramp,
            },
        }
    }
}

impl Load for Thrust {
    fn body(&self) -> usize {
        self.body
    }

    fn wrench(&self, t: f64, frame: &BodyFrame) -> Wrench {
        let s = self.schedule.factor(t);
        match self.frame {
            LoadFrame::Body => Wrench {
                force: frame.rot * self.force * s,
                torque: self.torque * s,
            },
            LoadFrame::Orbit | LoadFrame::Inertial => Wrench {
                force: self.force * s,
                torque: frame.rot.transpose() * self.torque * s,
            },
        }
    }

    fn breakpoints(&self) -> Vec<f64> {
        self.schedule.breakpoints()
    }

    /// A body-frame force turns with the body (∂(A F)/∂quaternion), an orbit-frame torque is
    /// seen from the turning body (∂(AᵀT)/∂quaternion); written whatever the schedule's factor.
    fn add_jacobian(&self, t: f64, frame: &BodyFrame, sink: &mut Sink, cols: JacobianColumns) {
        let s = self.schedule.factor(t);
        match self.frame {
            LoadFrame::Body => sink.add3xw(
                cols.row + frame.voff,
                cols.q + frame.qoff + 3,
                &(d_rotate(&frame.quat, &self.force) * s),
                4,
            ),
            LoadFrame::Orbit | LoadFrame::Inertial => sink.add3xw(
                cols.row + frame.voff + 3,
                cols.q + frame.qoff + 3,
                &(d_rotate_transpose(&frame.quat, &self.torque) * s),
                4,
            ),
        }
    }
}

/// Aerodynamic drag on a body in orbit through an exponential atmosphere at rest in the
/// inertial frame ([`AtmosphereConfig`]): with R = R₀x̂ + r the body's position from the
/// Earth's centre and w = v + n ẑ × R its velocity relative to the air,
/// F = −½ ρ(|R| − R_E) C_D A |w| w. State-dependent: ∂F/∂v = −½ρC_DA(|w|I + wwᵀ/|w|),
/// ∂F/∂r = ∂F/∂v · n[ẑ]× − F R̂ᵀ/H.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtmosphericDrag {
    /// Body index.
    pub body: usize,
    /// ½ C_D A, m².
    pub half_cda: f64,
    /// The orbit (radius and mean motion).
    pub field: OrbitField,
    /// R_E, m.
    pub earth_radius: f64,
    /// ρ₀, kg/m³.
    pub density: f64,
    /// h₀, m.
    pub density_altitude: f64,
    /// H, m.
    pub scale_height: f64,
}

impl AtmosphericDrag {
    /// Drag on `body` from its configuration and the orbit's.
    pub fn new(body: usize, drag: &DragConfig, field: OrbitField, air: &AtmosphereConfig) -> Self {
        AtmosphericDrag {
            body,
            half_cda: 0.5 * drag.coefficient * drag.area,
            field,
            earth_radius: air.earth_radius,
            density: air.density,
            density_altitude: air.density_altitude,
            scale_height: air.scale_height,
        }
    }

    /// (R, w, ρ) at the body's state.
    fn air(&self, frame: &BodyFrame) -> (Vector3<f64>, Vector3<f64>, f64) {
        let big_r = Vector3::new(self.field.radius + frame.r.x, frame.r.y, frame.r.z);
        let w = frame.vel + Vector3::z().cross(&big_r) * self.field.n;
        let h = big_r.norm() - self.earth_radius;
        let rho = self.density * (-(h - self.density_altitude) / self.scale_height).exp();
        (big_r, w, rho)
    }
}

impl Load for AtmosphericDrag {
    fn body(&self) -> usize {
        self.body
    }

    fn wrench(&self, _t: f64, frame: &BodyFrame) -> Wrench {
        let (_, w, rho) = self.air(frame);
        Wrench {
            force: -w * (rho * self.half_cda * w.norm()),
            torque: Vector3::zeros(),
        }
    }

    fn add_jacobian(&self, _t: f64, frame: &BodyFrame, sink: &mut Sink, cols: JacobianColumns) {
        let (big_r, w, rho) = self.air(frame);
        let wn = w.norm();
        let k = rho * self.half_cda;
        let force = -w * (k * wn);
        let dv = if wn > 0.0 {
            -(Matrix3::identity() * wn + w * w.transpose() / wn) * k
        } else {
            Matrix3::zeros()
        };
        let dr = dv * crate::math::rotation::skew(&Vector3::z()) * self.field.n
            - force * big_r.transpose() / (big_r.norm() * self.scale_height);
        sink.add3(cols.row + frame.voff, cols.q + frame.qoff, &dr);
        sink.add3(cols.row + frame.voff, cols.v + frame.voff, &dv);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_is_smooth_and_reaches_one() {
        let s = Schedule {
            start: 2.0,
            duration: 10.0,
            ramp: 1.0,
        };
        assert_eq!(s.factor(1.9), 0.0);
        assert_eq!(s.factor(2.0), 0.0);
        assert_eq!(s.factor(3.0), 1.0);
        assert_eq!(s.factor(7.0), 1.0);
        assert_eq!(s.factor(12.0), 0.0);
        assert!((s.factor(2.5) - 0.5).abs() < 1e-15);
        // Rate continuous at the ramp's ends: one-sided differences vanish like h².
        let h = 1e-4;
        for t in [2.0, 3.0, 11.0, 12.0] {
            assert!((s.factor(t + h) - s.factor(t)).abs() < 1e-10, "{t}");
            assert!((s.factor(t) - s.factor(t - h)).abs() < 1e-10, "{t}");
        }
    }
}
