//! Criterion benches over the stiff Kevlar scenario (models/kevlar-tumbling-target.toml,
//! Table 6 parameters, ANCF model):
//! - residual evaluation and Jacobian assembly against the number of ANCF elements (10–400);
//! - one full BDF (the file's order cap 2), ESDIRK34, ESDIRK547 and RK4 (at its proposed stable
//!   step) solve of the same case (20 elements, rtol 1e-6) over
//!   a short horizon, so their ratio can be read from one run.
//!
//! Run: `cargo bench --bench dae` (add `-- residual` etc. to filter).

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use tether_dae::config::IntegratorKind;
use tether_dae::dae::TetherDae;
use tether_dae::integrate::SolveOptions;
use tether_dae::scenario::{load_with, Overrides};
use tether_dae::system::System;
use tether_dae::{solve_system, Config};

fn kevlar(elements: usize) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/kevlar-tumbling-target.toml");
    let ov = Overrides {
        model: Some("ancf".into()),
        ancf_elements: Some(elements),
        ..Overrides::default()
    };
    load_with(&path, &ov).expect("the shipped Kevlar scenario loads")
}

fn kernels(c: &mut Criterion) {
    let mut group = c.benchmark_group("kernels");
    group
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    for n in [10usize, 25, 50, 100, 200, 400] {
        let dae = TetherDae::new(System::new(&kevlar(n)).unwrap());
        let y = dae.initial_state().unwrap();
        let mut out = vec![0.0; dae.n()];
        let mut values = vec![0.0; dae.pattern().nnz()];
        group.bench_with_input(BenchmarkId::new("residual", n), &n, |b, _| {
            b.iter(|| dae.residual(0.0, black_box(&y), &mut out))
        });
        group.bench_with_input(BenchmarkId::new("jacobian", n), &n, |b, _| {
            b.iter(|| dae.jacobian_values(0.0, black_box(&y), &mut values))
        });
    }
    group.finish();
}

fn solves(c: &mut Criterion) {
    let mut group = c.benchmark_group("solve");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    let config = kevlar(20);
    for method in [
        IntegratorKind::Bdf,
        IntegratorKind::Esdirk34,
        IntegratorKind::Esdirk547,
        IntegratorKind::Rk4,
    ] {
        let mut options = SolveOptions::from_config(&config);
        options.integrator = method;
        options.t_end = 0.2;
        options.output_interval = 0.01;
        options.rtol = 1e-6;
        options.atol_position = 1e-8;
        options.atol_velocity = 1e-6;
        group.bench_function(method.name(), |b| {
            b.iter(|| {
                solve_system(System::new(&config).unwrap(), &options)
                    .map(|s| s.statistics.counters.steps)
                    .unwrap_or(0)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, kernels, solves);
criterion_main!(benches);
