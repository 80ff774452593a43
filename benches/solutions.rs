//! Timings of the solution stage on a 6-DOF chain (12 states, the excavator's size):
//! complex modes, exact sampling of 2001 samples, and each direct method over 10 s with
//! 2001 samples at the default tolerances (rtol 1e-8, atol 1e-10).
//!
//! `cargo bench --bench solutions`

use criterion::{criterion_group, criterion_main, Criterion};
use excavator_dyn::analysis;
use excavator_dyn::model::{DirectMethod, DirectSettings, Sampling};
use excavator_dyn::solutions::direct;
use excavator_dyn::solutions::exact::ExactSolution;
use excavator_dyn::system::LinearSystem;
use nalgebra::DMatrix;
use std::hint::black_box;
use std::ops::ControlFlow;

fn chain6() -> LinearSystem {
    let n = 6;
    let masses = [120.0, 80.0, 60.0, 45.0, 30.0, 20.0];
    let springs = [9.0e4, 6.0e4, 4.5e4, 3.0e4, 2.0e4, 1.5e4, 1.0e4];
    let dampers = [300.0, 40.0, 150.0, 20.0, 90.0, 10.0, 60.0];
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    let mut f = DMatrix::zeros(n, n);
    for i in 0..n {
        m[(i, i)] = masses[i];
        k[(i, i)] = springs[i] + springs[i + 1];
        f[(i, i)] = dampers[i] + dampers[i + 1];
        if i + 1 < n {
            k[(i, i + 1)] = -springs[i + 1];
            k[(i + 1, i)] = -springs[i + 1];
            f[(i, i + 1)] = -dampers[i + 1];
            f[(i + 1, i)] = -dampers[i + 1];
        }
    }
    LinearSystem {
        coordinates: (0..n).map(|i| format!("theta{i}")).collect(),
        m,
        f,
        k,
    }
}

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
    c.bench_function("exact 2001 samples", |b| {
        b.iter(|| {
            let mut exact = ExactSolution::new(&sys, &modes, &y0, 1e8).expect("exact");
            let mut y = vec![0.0; 12];
            let mut acc = 0.0;
            for k in 0..sampling.count() {
                exact.state_at(sampling.time(k), &mut y);
                acc += y[0];
            }
            black_box(acc)
        })
    });
    c.bench_function("exact 2001 samples, matrix exponential", |b| {
        b.iter(|| {
            let mut exact = ExactSolution::new(&sys, &modes, &y0, 0.5).expect("exact");
            let mut y = vec![0.0; 12];
            let mut acc = 0.0;
            for k in 0..sampling.count() {
                exact.state_at(sampling.time(k), &mut y);
                acc += y[0];
            }
            black_box(acc)
        })
    });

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
