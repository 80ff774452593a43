//! Timings of the solution stage on a 6-DOF chain (12 states, the excavator's size):
//! complex modes, exact sampling of 2001 samples, and each direct method over 10 s with
//! 2001 samples at the default tolerances (rtol 1e-8, atol 1e-10).
//!
//! `cargo bench --bench solutions`

// The 6-DOF chain the solution tests use, from the tests' shared helpers.
#[path = "../tests/common/mod.rs"]
mod common;

use common::chain6;
use criterion::{criterion_group, criterion_main, Criterion};
use excavator_dyn::analysis;
use excavator_dyn::model::{DirectMethod, DirectSettings, Sampling};
use excavator_dyn::solutions::direct;
use excavator_dyn::solutions::exact::ExactSolution;
use std::hint::black_box;
use std::ops::ControlFlow;

fn y0() -> Vec<f64> {
    let mut y0 = vec![0.0; 12];
    y0[0] = 0.01;
    y0[9] = -2.0;
    y0
}

fn bench_solutions(c: &mut Criterion) {
    let sys = chain6();
    let y0 = y0();
    let sampling = Sampling::default();
    assert_eq!(sampling.count(), 2001);

    c.bench_function("complex_modes 6-DOF", |b| {
        b.iter(|| analysis::complex_modes(black_box(&sys)).expect("modes"))
    });

    let modes = analysis::complex_modes(&sys).expect("modes");
    // max_condition 1e8 keeps the modal path; 0.5 forces the matrix exponential.
    for (name, max_condition) in [
        ("exact 2001 samples", 1e8),
        ("exact 2001 samples, matrix exponential", 0.5),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| {
                let mut exact =
                    ExactSolution::new(&sys, &modes, &y0, max_condition).expect("exact");
                let mut y = vec![0.0; 12];
                let mut acc = 0.0;
                for k in 0..sampling.count() {
                    exact.state_at(sampling.time(k), &mut y);
                    acc += y[0];
                }
                black_box(acc)
            })
        });
    }

    let mut group = c.benchmark_group("direct 10 s, 2001 samples");
    group.sample_size(10);
    for method in [
        DirectMethod::Bdf,
        DirectMethod::TrBdf2,
        DirectMethod::Esdirk34,
        DirectMethod::GeneralizedAlpha,
    ] {
        let settings = DirectSettings {
            method,
            ..DirectSettings::default()
        };
        group.bench_function(method.name(), |b| {
            b.iter(|| {
                let mut acc = 0.0;
                direct::integrate(
                    &sys,
                    &y0,
                    &settings,
                    &sampling,
                    1_000_000,
                    &mut |_, _, y| {
                        acc += y[0];
                        ControlFlow::Continue(())
                    },
                )
                .expect("direct run");
                black_box(acc)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_solutions);
criterion_main!(benches);
