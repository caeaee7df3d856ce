//! The residual and Jacobian kernels allocate nothing per call: counted with a global
//! allocator that tallies every allocation made by this test binary.

mod common;

use std::alloc::{GlobalAlloc, Layout, System as Heap};
use std::sync::atomic::{AtomicUsize, Ordering};

use tether_dae::dae::TetherDae;
use tether_dae::system::System;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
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
        dae.residual(&y, &mut out);
        dae.jacobian_values(&y, &mut values);
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for _ in 0..10 {
            dae.residual(&y, &mut out);
            dae.jacobian_values(&y, &mut values);
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in 10 residual + Jacobian calls",
            after - before
        );
    }
}
