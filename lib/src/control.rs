//! Closed-loop control at a control period (`[control]`).
//!
//! Every `period` s, from the run's start, the run ([`crate::solve::solve_system_controlled`])
//! stops its integrator on the update time (every integrator steps to it, as to a load's
//! breakpoint), measures the state ([`measure`]), asks the [`Controller`] for its commands and
//! holds them until the next update (a zero-order hold). The reel's rate enters the natural
//! length of the reel-end element continuously (L(t) is piecewise linear with a kink at each
//! update), so the forces stay continuous in time and each integrator goes on from the update
//! time with its state: RK4 and DOPRI5 exactly (their first stage at the update time is the same
//! with either command), the implicit methods with their error control over the kink. A
//! rerun gives the same commands bit for bit: the updates fall on k·period, the controller is
//! made anew for each run and the measurement reads the integrator's state at the update.
//!
//! The built-in laws are tension set-point tracking through the reel ([`TensionSetPoint`]),
//! distance keeping by thrust ([`DistanceKeeping`]) and detumbling the target by the tether's
//! tension ([`Detumble`]); library users implement [`Controller`] and pass it to
//! [`crate::solve::solve_system_controlled`].

use nalgebra::Vector3;

use crate::config::{ControlConfig, ControlLaw, DetumbleActuator, DetumbleConfig};
use crate::system::System;

/// What a controller reads at an update (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time, s.
    pub t: f64,
    /// The tether's axial force at the reel (its chaser end), N.
    pub tension: f64,
    /// The deployed natural length L, m.
    pub deployed_length: f64,
    /// The pay-out rate L̇ held since the last update, m/s.
    pub reel_rate: f64,
    /// The chaser–target centre-of-mass distance, m.
    pub distance: f64,
    /// The unit vector from the chaser's centre of mass to the target's, system frame.
    pub direction: Vector3<f64>,
    /// Its rate, m/s.
    pub distance_rate: f64,
    /// The target's angular velocity, its body frame, rad/s.
    pub target_omega: Vector3<f64>,
    /// The target's angular momentum about its centre of mass, J·ω, its body frame, N·m·s.
    pub target_angular_momentum: Vector3<f64>,
    /// The lever of the main tether's force on the target: from its centre of mass to the
    /// point the force acts through (its attachment, or the junction P), target body frame, m
    /// ([`System::main_tether_ends`]).
    pub target_lever: Vector3<f64>,
    /// The unit vector from that point to the chaser's attachment, target body frame: the
    /// direction of the tether's pull on the target where the tether is straight.
    pub tether_direction: Vector3<f64>,
    /// The straight distance between the chaser's attachment and that point (the tether's
    /// span), m.
    pub span: f64,
    /// Its rate, m/s.
    pub span_rate: f64,
}

/// What a controller commands until its next update; `None` leaves a channel as it is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// The reel's pay-out rate, m/s (> 0 pays out), held within the reel's bounds.
    pub reel_rate: Option<f64>,
    /// A force on the chaser's centre of mass, system frame, N.
    pub chaser_force: Option<Vector3<f64>>,
    /// A torque on the chaser, its body frame, N·m (an attitude actuator).
    pub chaser_torque: Option<Vector3<f64>>,
    /// The tension the law aims at, N: what it regulates through the channels above, recorded
    /// beside the actual tension ([`crate::solve::Record::commanded_tension`]).
    pub commanded_tension: Option<f64>,
}

/// A controller run at a fixed period (Basilisk's flight software task beside the dynamics).
pub trait Controller {
    /// Its name in messages.
    fn name(&self) -> String;
    /// The control period, s (> 0).
    fn period(&self) -> f64;
    /// The commands from a measurement; an error stops the run there with its message.
    fn update(&mut self, measurement: &Measurement) -> Result<Command, String>;
}

/// The measurement of `system` at time t (s) in state (q, v).
pub fn measure(system: &System, t: f64, q: &[f64], v: &[f64]) -> Measurement {
    let frames = system.frames(q, v);
    let (c, g) = (&frames[0], &frames[1]);
    let d = g.r - c.r;
    let distance = d.norm();
    let target = &system.bodies[1];
    let reel = system.reel.as_ref();
    let unit_rate = |d: Vector3<f64>, rate: Vector3<f64>| {
        let n = d.norm();
        if n > 0.0 {
            (d / n, d.dot(&rate) / n)
        } else {
            (Vector3::zeros(), 0.0)
        }
    };
    let (direction, distance_rate) = unit_rate(d, g.vel - c.vel);
    let [start, end] = system.main_tether_ends;
    let target_lever = g.rot.transpose() * (end.position(&frames, q) - g.r);
    let to_chaser = start.position(&frames, q) - end.position(&frames, q);
    let (along, span_rate) = unit_rate(
        to_chaser,
        start.velocity(&frames, v) - end.velocity(&frames, v),
    );
    Measurement {
        t,
        tension: system.tension(&system.chaser_axial_force, t, q, v),
        deployed_length: reel.map_or(system.main_tether_length, |r| r.deployed_length(t)),
        reel_rate: reel.map_or(0.0, |r| r.rate(t)),
        distance,
        direction,
        distance_rate,
        target_omega: g.omega,
        target_angular_momentum: target.inertia * g.omega,
        target_lever,
        tether_direction: g.rot.transpose() * along,
        span: to_chaser.norm(),
        span_rate,
    }
}

/// Tension set-point tracking through the reel: the law
/// L̇ = k_p·(T − T*) + k_i·∫(T − T*) dt on the tension T at the reel, paying out while the
/// tension is above the set-point T*; proportional unless an integral time T_i is given
/// (k_i = k_p/T_i). The reel integrates the rate into L, so the proportional law alone already
/// holds T* without offset wherever the tension has an equilibrium in L (a spinning assembly,
/// whose centrifugal tension H²/(μd³) falls as the distance d grows); the integral removes the
/// offset where the bodies drift apart or together (a tow). For a quasi-static plant
/// dT/dt = −k·L̇ the proportional loop has the time constant 1/(k·k_p): the default
/// k_p = L/(EA·τ) gives τ for bodies held apart (k = EA/L); a spinning assembly has
/// k ≈ 3T/d, far softer, and is given its gain (`control.gain`). The rate is held within
/// ±`max_rate` and the reel's bounds, and the integral stops growing while the rate is held
/// there (conditional integration, no wind-up). τ should be several control periods and
/// slower than the tether's axial mode, which the quasi-static plant leaves out.
#[derive(Debug, Clone, PartialEq)]
pub struct TensionSetPoint {
    /// T*, N.
    pub set_point: f64,
    /// k_p, m/s per N (`None`: L/(EA·τ) at each update).
    pub gain: Option<f64>,
    /// τ, s.
    pub time_constant: f64,
    /// T_i, s (`None`: proportional).
    pub integral_time: Option<f64>,
    /// The largest rate, m/s.
    pub max_rate: f64,
    /// The control period, s.
    pub period: f64,
    /// The main tether's EA, N.
    pub ea: f64,
    /// ∫(T − T*) dt so far, N·s.
    pub integral: f64,
}

impl Controller for TensionSetPoint {
    fn name(&self) -> String {
        format!("the tension set-point law (T* = {} N)", self.set_point)
    }

    fn period(&self) -> f64 {
        self.period
    }

    fn update(&mut self, m: &Measurement) -> Result<Command, String> {
        let error = m.tension - self.set_point;
        let kp = self
            .gain
            .unwrap_or(m.deployed_length / (self.ea * self.time_constant));
        let ki = self.integral_time.map_or(0.0, |ti| kp / ti);
        let rate = kp * error + ki * (self.integral + error * self.period);
        let held = rate.clamp(-self.max_rate, self.max_rate);
        if held == rate {
            self.integral += error * self.period;
        }
        Ok(Command {
            reel_rate: Some(held),
            commanded_tension: Some(self.set_point),
            ..Command::default()
        })
    }
}

/// Distance keeping by the chaser's thrust along the line to the target: the critically
/// damped PD law F = −u·d̂, u = m_c·((d* − d)/τ² − 2ḋ/τ) held within ±`max_force`, with d the
/// chaser–target distance, d̂ the unit vector from chaser to target and m_c the chaser's mass.
/// Where the tether is slack the bodies' relative motion is m_c·d̈ = u (the target free), so
/// d follows d* with the double pole −1/τ; where it is taut the thrust tows the target and the
/// distance settles where the tether's tension balances it.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceKeeping {
    /// d*, m.
    pub set_point: f64,
    /// τ, s.
    pub time_constant: f64,
    /// The largest force, N.
    pub max_force: f64,
    /// The chaser's mass, kg.
    pub mass: f64,
    /// The control period, s.
    pub period: f64,
}

/// The push u = m·((d* − d)/τ² − 2ḋ/τ) (N, > 0 away from the target) of the critically damped
/// PD law that brings a body of mass m (kg) to the centres' distance d* (m) with the double
/// pole −1/τ (τ in s), at the measurement `m`.
fn distance_push(mass: f64, set_point: f64, tau: f64, m: &Measurement) -> f64 {
    mass * ((set_point - m.distance) / (tau * tau) - 2.0 * m.distance_rate / tau)
}

impl Controller for DistanceKeeping {
    fn name(&self) -> String {
        format!("the distance-keeping law (d* = {} m)", self.set_point)
    }

    fn period(&self) -> f64 {
        self.period
    }

    fn update(&mut self, m: &Measurement) -> Result<Command, String> {
        let u = distance_push(self.mass, self.set_point, self.time_constant, m)
            .clamp(-self.max_force, self.max_force);
        Ok(Command {
            chaser_force: Some(-m.direction * u),
            ..Command::default()
        })
    }
}

/// Detumbling the target by the main tether's tension (derived in docs/detumbling.md).
///
/// The tether pulls the target with T·ê at the point P (lever **r** from its centre of mass,
/// ê the unit vector from P to the chaser's attachment), so its torque is τ = T·(**r** × ê)
/// and the target's rotational energy E = ½ωᵀJω changes at dE/dt = ω·τ = T·s with
/// s = ω·(**r** × ê) = ê·(ω × **r**), the rate at which the rotation moves P towards the
/// chaser (m/s). A constant tension T₀ only trades E against the potential −T₀·(ê·**r**) (for ê
/// fixed, which the chaser at a distance much larger than |**r**| makes nearly so): the
/// function V = E − T₀·(ê·**r**) has dV/dt = (T − T₀)·s. The law commands
///
/// T* = clamp(T₀ − c·s, T_min, T_max),  T_min ≤ T₀ ≤ T_max,
///
/// so T* − T₀ is 0 or of the sign of −s and (T* − T₀)·s ≤ 0 (= −c·s² unclamped): V never
/// grows where the tension follows T*, and the tension acts as a damper of rate c on P's
/// rotational motion along the tether. Near the aligned rest (P on the line to the chaser)
/// s ≈ −|**r**|·θ·θ̇ is second order in the swing angle θ, so in the linear band the last of
/// a libration decays slowly (its energy as 1/t); held at its bounds the law takes a fixed
/// fraction of the swing's energy per swing. The law is derived here, not taken from a
/// source; see docs/detumbling.md for the related work.
///
/// The tension is regulated by `actuator`:
/// - [`DetumbleActuator::Reel`]: the reel's rate L̇ = ṡ_p + ½·s̈_p·h + (T − T*)/(k·τ), s_p the
///   span from the chaser's attachment to P, its acceleration estimated from the last two
///   updates (h the period), k = EA/L: with T = k·(s_p − L) the tension then follows T* with
///   the time constant τ, the span's rate fed forward. The chaser's thrust, away from the
///   target, keeps the centres' distance d at its value d* at the first update:
///   F = T·M/(M − m_c) + m_c·((d* − d)/τ_d² − 2ḋ/τ_d) (M the total mass, m_c the chaser's; T
///   the measured tension): the first term gives the chaser the target's acceleration in the
///   tow, the second is [`DistanceKeeping`]'s critically damped PD law on what is left, so
///   the span's changes with the rotation go to the reel, not to the chaser.
/// - [`DetumbleActuator::Thrust`]: the tether's length fixed, the chaser's thrust
///   F = T*·M/(M − m_c) away from the target: the force whose quasi-static tow has the
///   tension T*.
///
/// Both forces are held within `max_force`, the reel's rate within ±`max_rate` and the
/// reel's bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Detumble {
    /// The law's parameters (T₀, c, the bounds, the actuator and its limits).
    pub law: DetumbleConfig,
    /// The control period h, s.
    pub period: f64,
    /// The main tether's EA, N.
    pub ea: f64,
    /// The chaser's mass m_c, kg.
    pub chaser_mass: f64,
    /// M/(M − m_c): the tow force per newton of tension at the chaser.
    pub tow_ratio: f64,
    /// The span's rate at the last update, m/s.
    pub last_span_rate: Option<f64>,
    /// d*, the centres' distance at the first update, m.
    pub distance: Option<f64>,
}

impl Detumble {
    /// T* for the measurement `m`, N.
    pub fn commanded_tension(&self, m: &Measurement) -> f64 {
        let s = m
            .target_omega
            .dot(&m.target_lever.cross(&m.tether_direction));
        let law = &self.law;
        (law.set_point - law.damping * s).clamp(law.min_tension, law.max_tension)
    }
}

impl Controller for Detumble {
    fn name(&self) -> String {
        let by = match self.law.actuator {
            DetumbleActuator::Reel => "the reel",
            DetumbleActuator::Thrust => "thrust",
        };
        format!(
            "the detumbling law by {by} (T0 = {} N, c = {} N·s/m)",
            self.law.set_point, self.law.damping
        )
    }

    fn period(&self) -> f64 {
        self.period
    }

    fn update(&mut self, m: &Measurement) -> Result<Command, String> {
        let target = self.commanded_tension(m);
        let law = self.law;
        let (force, reel_rate) = match law.actuator {
            DetumbleActuator::Reel => {
                let h = self.period;
                let acceleration = self.last_span_rate.map_or(0.0, |r| (m.span_rate - r) / h);
                self.last_span_rate = Some(m.span_rate);
                let k = self.ea / m.deployed_length;
                let rate = m.span_rate
                    + 0.5 * acceleration * h
                    + (m.tension - target) / (k * law.time_constant);
                let hold = *self.distance.get_or_insert(m.distance);
                let keep = distance_push(self.chaser_mass, hold, law.distance_time_constant, m);
                (
                    m.tension * self.tow_ratio + keep,
                    Some(rate.clamp(-law.max_rate, law.max_rate)),
                )
            }
            DetumbleActuator::Thrust => (target * self.tow_ratio, None),
        };
        let force = force.clamp(-law.max_force, law.max_force);
        Ok(Command {
            reel_rate,
            chaser_force: Some(-m.direction * force),
            commanded_tension: Some(target),
            ..Command::default()
        })
    }
}

/// The built-in controller of `config` for `system`.
pub fn built_in(config: &ControlConfig, system: &System) -> Box<dyn Controller> {
    match config.law {
        ControlLaw::Tension {
            set_point,
            gain,
            time_constant,
            integral_time,
            max_rate,
        } => Box::new(TensionSetPoint {
            set_point,
            gain,
            integral_time,
            time_constant,
            max_rate,
            period: config.period,
            ea: system.main_tether_stiffness * system.main_tether_length,
            integral: 0.0,
        }),
        ControlLaw::Distance {
            set_point,
            time_constant,
            max_force,
        } => Box::new(DistanceKeeping {
            set_point,
            time_constant,
            max_force,
            mass: system.bodies[0].mass,
            period: config.period,
        }),
        ControlLaw::Detumble(law) => {
            let total = system.total_mass();
            let chaser_mass = system.bodies[0].mass;
            Box::new(Detumble {
                law,
                period: config.period,
                ea: system.main_tether_stiffness * system.main_tether_length,
                chaser_mass,
                tow_ratio: total / (total - chaser_mass),
                last_span_rate: None,
                distance: None,
            })
        }
    }
}
