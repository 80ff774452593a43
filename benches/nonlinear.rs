//! The nonlinear model (docs/model.md §10): the default 16 t run with `"nonlinear": {}`
//! (exact + bdf + nonlinear BDF with its 100 × tighter cross-check), the same without the
//! linear direct method, and the critical-disturbance study of the default machine.
//!
//! `cargo bench --bench nonlinear`

use criterion::{criterion_group, criterion_main, Criterion};
use excavator_dyn::critical::{self, CriticalStreamEvent};
use excavator_dyn::events::Event;
use excavator_dyn::examples::default_request;
use excavator_dyn::model::{DirectMethod, Limits, NonlinearSettings};
use excavator_dyn::pipeline::{self, Control};
use std::ops::ControlFlow;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let limits = Limits::default();

    let mut request = default_request(80.0);
    request.nonlinear = Some(NonlinearSettings::default());
    let prepared = pipeline::prepare(request.clone(), &limits).expect("valid");
    c.bench_function(
        "nonlinear default run, exact + bdf + nonlinear, serialized to NDJSON",
        |b| {
            let mut out = Vec::with_capacity(1 << 21);
            b.iter(|| {
                out.clear();
                prepared.run(&Control::unlimited(), &mut |e: Event| {
                    serde_json::to_writer(&mut out, &e).expect("serializes");
                    out.push(b'\n');
                    ControlFlow::Continue(())
                });
                out.len()
            })
        },
    );

    let mut no_direct = request;
    no_direct.direct.method = DirectMethod::None;
    let no_direct = pipeline::prepare(no_direct, &limits).expect("valid");
    c.bench_function(
        "nonlinear default run, exact + nonlinear (direct none), serialized to NDJSON",
        |b| {
            let mut out = Vec::with_capacity(1 << 21);
            b.iter(|| {
                out.clear();
                no_direct.run(&Control::unlimited(), &mut |e: Event| {
                    serde_json::to_writer(&mut out, &e).expect("serializes");
                    out.push(b'\n');
                    ControlFlow::Continue(())
                });
                out.len()
            })
        },
    );

    let body = serde_json::to_vec(&default_request(80.0)).expect("serializes");
    c.bench_function(
        "critical study of the default machine (prepare + run, serialized)",
        |b| {
            let mut out = Vec::with_capacity(1 << 16);
            b.iter(|| {
                out.clear();
                let study = critical::prepare(&body, &limits).expect("valid");
                study.run(&Control::unlimited(), &mut |e: CriticalStreamEvent| {
                    serde_json::to_writer(&mut out, &e).expect("serializes");
                    out.push(b'\n');
                    ControlFlow::Continue(())
                });
                out.len()
            })
        },
    );
}

criterion_group! {
    name = benches;
    // Few, short samples: a critical study is a few dozen nonlinear runs, and the machine
    // has 2 cores shared with builds.
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
