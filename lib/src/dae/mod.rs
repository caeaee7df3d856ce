//! The tethered system as a semi-explicit index-1 DAE, M_y ẏ = F(y).
//!
//! With joints (the ANCF model), the index-3 equations of motion (Eq. 15) are reduced to index 1
//! by taking the accelerations a and the joint forces λ as algebraic unknowns under the
//! stabilised acceleration-level constraint (Eq. 20 with Baumgarte terms):
//!
//! ```text
//!   q̇ = N(q) v                                   (differential, mass 1)
//!   v̇ = a                                        (differential, mass 1)
//!   0 = f(q, v) − M a − G(q)ᵀ λ                  (algebraic, mass 0)
//!   0 = G(q) a + c(q, v) + 2ω_b Φ̇ + ω_b² Φ        (algebraic, mass 0)
//! ```
//!
//! so y = [q, v, a, λ] and the DAE mass matrix is constant, diagonal and singular. Without joints
//! (dumbbell and lumped-mass models) the same interface gives the ODE
//! diag(I, M)·[q̇; v̇] = [N(q)v; f(q, v)] with y = [q, v] and a constant, non-singular mass.
//!
//! The Jacobian ∂F/∂y is analytic and sparse. Its structural pattern is recorded once by running
//! the assembly in recording mode (see [`crate::math::sparse`]), including entries that are
//! zero at the moment (a slack segment); each evaluation refills the values in place.

use std::cell::RefCell;

use crate::config::Config;
pub use crate::math::sparse::{Pattern, Sink};
use crate::system::{AssemblyError, JacobianColumns, System, Workspace};

/// Layout of y.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Number of positions.
    pub nq: usize,
    /// Number of velocities.
    pub nv: usize,
    /// Number of constraint equations (joint-force unknowns).
    pub nc: usize,
    /// Whether a and λ are unknowns (the system has joints).
    pub constrained: bool,
}

impl Layout {
    /// Total number of unknowns.
    pub fn n(&self) -> usize {
        if self.constrained {
            self.nq + 2 * self.nv + self.nc
        } else {
            self.nq + self.nv
        }
    }
    /// Offset of v in y.
    pub fn v(&self) -> usize {
        self.nq
    }
    /// Offset of a in y (constrained only).
    pub fn a(&self) -> usize {
        self.nq + self.nv
    }
    /// Offset of λ in y (constrained only).
    pub fn lambda(&self) -> usize {
        self.nq + 2 * self.nv
    }
    /// Number of differential unknowns (q and v).
    pub fn n_differential(&self) -> usize {
        self.nq + self.nv
    }
}

/// What [`TetherDae::check_jacobian_writes`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteCheck {
    /// Writes the assembly made.
    pub writes: usize,
    /// Slots the pattern recorded (one per write of the recording assembly).
    pub slots: usize,
    /// Writes not at the (row, column) of their recorded slot, or beyond the last slot.
    pub misplaced: usize,
    /// The first misplaced write: (index, row, column).
    pub first_misplaced: Option<(usize, usize, usize)>,
}

/// The DAE of an assembled [`System`].
#[derive(Debug)]
pub struct TetherDae {
    /// The system.
    pub system: System,
    /// Layout of y.
    pub layout: Layout,
    /// Time (s) at the integrator's τ = 0: the residual and the Jacobian at τ evaluate the
    /// loads at `time_origin + τ` (a restart from a saved state at t₀ runs on τ = t − t₀).
    /// Default 0.
    pub time_origin: f64,
    /// A controller's period, s: its updates at τ = k·period are stops every integrator steps
    /// to ([`TetherDae::breakpoints`]). Default none.
    pub control_period: Option<f64>,
    /// The τ of the controller's update 0 (its updates fall at `control_origin` + k·period):
    /// 0, or −τ₀ for a DAE that goes on at τ₀ from another ([`TetherDae::restarted_at`]).
    pub control_origin: f64,
    pattern: Pattern,
    mass: Vec<(usize, usize, f64)>,
    work: RefCell<Workspace>,
}

impl TetherDae {
    /// Builds the DAE and its Jacobian pattern.
    pub fn new(system: System) -> TetherDae {
        let nc = system.nc();
        let layout = Layout {
            nq: system.nq,
            nv: system.nv,
            nc,
            constrained: nc > 0,
        };
        let mass = if layout.constrained {
            (0..layout.n_differential()).map(|i| (i, i, 1.0)).collect()
        } else {
            let mut m: Vec<(usize, usize, f64)> = (0..layout.nq).map(|i| (i, i, 1.0)).collect();
            m.extend(
                system
                    .mass_entries
                    .iter()
                    .map(|&(i, j, v)| (layout.nq + i, layout.nq + j, v)),
            );
            m
        };
        let work = RefCell::new(system.workspace());
        let mut dae = TetherDae {
            system,
            layout,
            time_origin: 0.0,
            control_period: None,
            control_origin: 0.0,
            pattern: Pattern::build(0, 0, &[]),
            mass,
            work,
        };
        let y0 = dae
            .initial_state()
            .unwrap_or_else(|_| vec![0.0; layout.n()]);
        let mut writes = Vec::new();
        dae.assemble_jacobian(0.0, &y0, &mut Sink::Record(&mut writes));
        dae.pattern = Pattern::build(layout.n(), layout.n(), &writes);
        dae
    }

    /// The DAE that goes on from (q, v) at τ = `tau` of this one, on its own clock τ' = τ − `tau`:
    /// the same system (a copy, see [`System::follow_commands`]) starting there, its loads,
    /// breakpoints and controller updates where this one has them.
    pub fn restarted_at(&self, tau: f64, q: &[f64], v: &[f64]) -> Result<TetherDae, String> {
        let mut system = self.system.clone();
        system.set_initial_state(q, v)?;
        let mut dae = TetherDae::new(system);
        dae.time_origin = self.time_origin + tau;
        dae.control_period = self.control_period;
        dae.control_origin = self.control_origin - tau;
        Ok(dae)
    }

    /// Assembles the system of `config` ([`System::new`]) and builds its DAE.
    pub fn from_config(config: &Config) -> Result<TetherDae, AssemblyError> {
        System::new(config).map(TetherDae::new)
    }

    /// Number of unknowns.
    pub fn n(&self) -> usize {
        self.layout.n()
    }

    /// The Jacobian's structural pattern.
    pub fn pattern(&self) -> &Pattern {
        &self.pattern
    }

    /// The DAE mass matrix as (row, col, value) entries (constant).
    pub fn mass(&self) -> &[(usize, usize, f64)] {
        &self.mass
    }

    /// The loads' and the reel's breakpoints ([`System::breakpoints`]), the reel's limit and the
    /// controller's updates on the integrator's time τ inside (0, τ_end), ascending: the times
    /// every integrator steps to.
    pub fn breakpoints(&self, tau_end: f64) -> Vec<f64> {
        let mut t = self.system.breakpoints();
        if let Some((limit, _)) = self.reel_limit(tau_end) {
            t.push(limit);
        }
        t.sort_by(f64::total_cmp);
        let mut tau: Vec<f64> = t
            .into_iter()
            .map(|t| t - self.time_origin)
            .filter(|&tau| tau > 0.0 && tau < tau_end)
            .collect();
        if let Some(period) = self.control_period {
            // Updates at origin + k·period inside (0, τ_end), none within 1e-9·period after 0
            // (there the run, or the run it goes on from, makes the update).
            let origin = self.control_origin;
            let first = ((-origin) / period + 1e-9).floor() as usize + 1;
            let last = ((tau_end - origin) / period).ceil() as usize;
            tau.extend((first..last).map(|k| origin + k as f64 * period));
            tau.sort_by(f64::total_cmp);
        }
        tau.dedup();
        tau
    }

    /// Where the reel reaches a bound before τ = `tau_end`, on the system's clock (s), and
    /// which ([`crate::system::reel::Reel::limit`]).
    pub fn reel_limit(&self, tau_end: f64) -> Option<(f64, &'static str)> {
        self.system
            .reel
            .as_ref()
            .and_then(|r| r.limit(self.time_origin + tau_end))
    }

    /// Whether unknown i is algebraic (zero row of the mass matrix).
    pub fn is_algebraic(&self, i: usize) -> bool {
        self.layout.constrained && i >= self.layout.n_differential()
    }

    /// y at τ = 0: the system's initial state, with consistent accelerations and joint forces
    /// from the acceleration-level system (loads at [`TetherDae::time_origin`]) when there are
    /// joints.
    pub fn initial_state(&self) -> Result<Vec<f64>, String> {
        let (q, v) = self.system.initial_state();
        self.state_from(&q, &v)
    }

    /// y from positions and velocities, with consistent a and λ.
    pub fn state_from(&self, q: &[f64], v: &[f64]) -> Result<Vec<f64>, String> {
        self.state_at(0.0, q, v)
    }

    /// As [`TetherDae::state_from`] at τ = `tau` (loads and the reel at time_origin + τ).
    pub fn state_at(&self, tau: f64, q: &[f64], v: &[f64]) -> Result<Vec<f64>, String> {
        let l = self.layout;
        let mut y = vec![0.0; l.n()];
        y[..l.nq].copy_from_slice(q);
        y[l.v()..l.v() + l.nv].copy_from_slice(v);
        if l.constrained {
            let (head, tail) = y.split_at_mut(l.lambda());
            let acc = &mut head[l.a()..];
            self.system.accelerations(
                self.time_origin + tau,
                q,
                v,
                &mut self.work.borrow_mut(),
                acc,
                tail,
            )?;
        }
        Ok(y)
    }

    /// Splits y into (q, v).
    pub fn positions_velocities<'a>(&self, y: &'a [f64]) -> (&'a [f64], &'a [f64]) {
        let l = self.layout;
        (&y[..l.nq], &y[l.v()..l.v() + l.nv])
    }

    /// F(τ, y) into `out` (length n), τ the integrator's time (s, the loads are evaluated at
    /// [`TetherDae::time_origin`] + τ); it matters only with loads.
    pub fn residual(&self, tau: f64, y: &[f64], out: &mut [f64]) {
        let t = self.time_origin + tau;
        let l = self.layout;
        let (q, v) = self.positions_velocities(y);
        let (rq, rest) = out.split_at_mut(l.nq);
        self.system.position_rates(q, v, rq);
        if !l.constrained {
            self.system.forces(t, q, v, rest, None);
            return;
        }
        let a = &y[l.a()..l.a() + l.nv];
        let lambda = &y[l.lambda()..];
        let (rv, rest) = rest.split_at_mut(l.nv);
        rv.copy_from_slice(a);
        let (ra, rl) = rest.split_at_mut(l.nv);
        self.system.forces(t, q, v, ra, None);
        for &(i, j, m) in &self.system.mass_entries {
            ra[i] -= m * a[j];
        }
        self.system.add_joint_forces(q, v, lambda, ra, None);
        self.system.constraints(q, v, a, rl, None);
    }

    /// ∂F/∂y at (τ, y), values in the order of [`TetherDae::pattern`] (τ as in
    /// [`TetherDae::residual`]).
    pub fn jacobian_values(&self, tau: f64, y: &[f64], values: &mut [f64]) {
        let mut sink = Sink::fill(values, &self.pattern);
        self.assemble_jacobian(self.time_origin + tau, y, &mut sink);
        debug_assert_eq!(sink.writes(), self.pattern.slots.len());
    }

    /// Replays the Jacobian assembly at `y` through a checking sink (no values): every write
    /// must land in the slot recorded for it when the pattern was built, which holds only if the
    /// assembly makes the same writes in the same order at every state. Costs one assembly; the
    /// tests call it, [`TetherDae::jacobian_values`] does not.
    pub fn check_jacobian_writes(&self, t: f64, y: &[f64]) -> WriteCheck {
        let mut sink = Sink::Check {
            pattern: &self.pattern,
            k: 0,
            misplaced: 0,
            first: None,
        };
        self.assemble_jacobian(self.time_origin + t, y, &mut sink);
        match sink {
            Sink::Check {
                k,
                misplaced,
                first,
                ..
            } => WriteCheck {
                writes: k,
                slots: self.pattern.slots.len(),
                misplaced,
                first_misplaced: first,
            },
            _ => unreachable!("the sink was made in check mode"),
        }
    }

    fn assemble_jacobian(&self, t: f64, y: &[f64], sink: &mut Sink) {
        let l = self.layout;
        let (q, v) = self.positions_velocities(y);
        self.system
            .add_position_rate_jacobian(q, v, sink, 0, 0, l.v());
        let mut scratch = self.work.borrow_mut();
        if !l.constrained {
            let cols = JacobianColumns {
                row: l.nq,
                q: 0,
                v: l.v(),
            };
            self.system
                .forces(t, q, v, scratch.force_buffer(), Some((sink, cols)));
            return;
        }
        for i in 0..l.nv {
            sink.add(l.v() + i, l.a() + i, 1.0);
        }
        let a = &y[l.a()..l.a() + l.nv];
        let lambda = &y[l.lambda()..];
        let f = scratch.force_buffer();
        let cols = JacobianColumns {
            row: l.a(),
            q: 0,
            v: l.v(),
        };
        self.system.forces(t, q, v, f, Some((sink, cols)));
        for &(i, j, m) in &self.system.mass_entries {
            sink.add(l.a() + i, l.a() + j, -m);
        }
        self.system
            .add_joint_forces(q, v, lambda, f, Some((sink, cols, l.lambda())));
        let r = scratch.constraint_buffer();
        let ccols = JacobianColumns {
            row: l.lambda(),
            q: 0,
            v: l.v(),
        };
        self.system
            .constraints(q, v, a, r, Some((sink, ccols, l.a())));
    }
}
