//! The whole default run (the 16 t machine, 10 s, 2001 samples, exact + bdf at rtol 1e-8),
//! its stages, and serialization of the event stream.
//!
//! `cargo bench --bench run`

use criterion::{criterion_group, criterion_main, Criterion};
use excavator_dyn::events::Event;
use excavator_dyn::examples::default_request;
use excavator_dyn::model::{DirectMethod, Limits};
use excavator_dyn::pipeline::{self, Control};
use std::hint::black_box;
use std::io::Write;
use std::ops::ControlFlow;

fn bench(c: &mut Criterion) {
    let limits = Limits::default();
    let request = default_request(80.0);
    let body = serde_json::to_vec(&request).expect("serializes");

    c.bench_function("prepare (parse + validate + assemble)", |b| {
        b.iter(|| black_box(pipeline::prepare_bytes(&body, &limits).expect("valid")))
    });

    let prepared = pipeline::prepare_bytes(&body, &limits).expect("valid");
    c.bench_function(
        "default run, exact + bdf rtol 1e-8, events discarded",
        |b| {
            b.iter(|| {
                let mut n = 0usize;
                prepared.run(&Control::unlimited(), &mut |e: Event| {
                    n += black_box(&e).name().len();
                    ControlFlow::Continue(())
                });
                n
            })
        },
    );

    c.bench_function("default run, exact + bdf, serialized to NDJSON", |b| {
        let mut out = Vec::with_capacity(1 << 20);
        b.iter(|| {
            out.clear();
            prepared.run(&Control::unlimited(), &mut |e: Event| {
                serde_json::to_writer(&mut out, &e).expect("serializes");
                out.push(b'\n');
                ControlFlow::Continue(())
            });
            out.len()
        })
    });

    let mut exact_only = default_request(80.0);
    exact_only.direct.method = DirectMethod::None;
    let exact_only = pipeline::prepare(exact_only, &limits).expect("valid");
    c.bench_function("default run, exact only", |b| {
        b.iter(|| {
            exact_only.run(&Control::unlimited(), &mut |e: Event| {
                black_box(e);
                ControlFlow::Continue(())
            })
        })
    });

    // Serialization alone: the 2001 sample events of one run.
    let (events, _) = pipeline::collect(&prepared, &Control::unlimited());
    let samples: Vec<&Event> = events.iter().filter(|e| e.name() == "sample").collect();
    c.bench_function("serialize 2001 sample events", |b| {
        let mut out = Vec::with_capacity(1 << 20);
        b.iter(|| {
            out.clear();
            for e in &samples {
                serde_json::to_writer(&mut out, e).expect("serializes");
                out.write_all(b"\n").expect("in memory");
            }
            out.len()
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
