//! The residual and Jacobian kernels allocate nothing per call: counted with a global
//! allocator that tallies the allocations of the calling thread (the test harness's own
//! threads allocate while a test counts, e.g. to print another test's result).

mod common;

use std::alloc::{GlobalAlloc, Layout, System as Heap};

use tether_dae::dae::TetherDae;
use tether_dae::system::System;

struct Counting;

thread_local! {
    /// This thread's allocations (const-initialised: reading it allocates nothing).
    static THREAD_ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Allocations made so far by the calling thread.
fn allocations() -> usize {
    THREAD_ALLOCATIONS.with(|c| c.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: the thread-local may be gone while a thread exits.
        let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { Heap.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { Heap.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn residual_and_jacobian_allocate_nothing() {
    for (name, config) in common::six_combinations(5, 4) {
        let dae = TetherDae::new(System::new(&config).unwrap());
        let y = dae.initial_state().unwrap();
        let mut out = vec![0.0; dae.n()];
        let mut values = vec![0.0; dae.pattern().nnz()];
        // Warm up once (nothing lazily initialised should remain), then count.
        dae.residual(0.0, &y, &mut out);
        dae.jacobian_values(0.0, &y, &mut values);
        let before = allocations();
        for _ in 0..10 {
            dae.residual(0.0, &y, &mut out);
            dae.jacobian_values(0.0, &y, &mut values);
        }
        let after = allocations();
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in 10 residual + Jacobian calls",
            after - before
        );
    }
}

/// RK4's per-stage work — the acceleration-level solve (forces, one banded mass solve, the
/// Schur complement on the joint forces with the precomputed tether columns), the position
/// rates — and its instability checks every 64 steps (energy, joint drift) allocate nothing:
/// the calls `integrate::rk4` makes, one by one.
#[test]
fn rk4_stage_work_allocates_nothing() {
    for (name, config) in common::six_combinations(5, 4) {
        let system = System::new(&config).unwrap();
        let (q, v) = system.initial_state();
        let mut work = system.workspace();
        let mut acc = vec![0.0; system.nv];
        let mut lambda = vec![0.0; system.nc()];
        let mut rates = vec![0.0; system.nq];
        system
            .accelerations(0.0, &q, &v, &mut work, &mut acc, &mut lambda)
            .unwrap();
        let before = allocations();
        let mut energy = 0.0;
        for _ in 0..10 {
            system
                .accelerations(0.0, &q, &v, &mut work, &mut acc, &mut lambda)
                .unwrap();
            system.position_rates(&q, &v, &mut rates);
            let (ke, pe) = system.energy(&q, &v);
            energy += ke + pe;
            let (phi, _) = system.constraint_violation(&q, &v);
            energy += phi;
        }
        let after = allocations();
        assert!(energy.is_finite());
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in 10 RK4 stages and checks",
            after - before
        );
    }
}
