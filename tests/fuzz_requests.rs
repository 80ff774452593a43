//! A bounded fuzz of request parsing and validation (a proptest harness standing in for
//! libFuzzer, which needs a nightly toolchain this project does not use): mutated copies of
//! real requests — bytes flipped, cut, spliced, numbers replaced by extremes — must never
//! panic, and every refusal must carry a JSON pointer that is well formed (empty, or
//! starting with `/`). `PROPTEST_CASES=100000 cargo test --release --test fuzz_requests`
//! runs it longer.

use excavator_dyn::model::Limits;
use excavator_dyn::{measure, pipeline, sweep};
use proptest::prelude::*;

const SEEDS: [&str; 4] = [
    include_str!("../api/examples/excavator-16t.json"),
    include_str!("../api/examples/sweep-paper-80-90c.json"),
    r#"{"model":{"kind":"matrices","coordinates":["x1","x2"],"M":[[1,0],[0,2]],"F":[[0.4,-0.1],[-0.1,0.3]],"K":[[40,-10],[-10,20]]},"initial":{"displacement":{"x1":0.01}},"sampling":{"t_end_s":0.5,"interval_s":0.01}}"#,
    r#"{"csv":"t,c1,c3\n0,0.001,2.65\n0.01,0.0005,2.66\n0.02,-0.0004,2.655\n"}"#,
];

const EXTREMES: [&str; 8] = [
    "1e308",
    "-1e308",
    "1e-320",
    "0",
    "-0",
    "1e400",
    "18446744073709551616",
    "\"NaN\"",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Cut(usize),
    Splice(usize, usize, usize),
    Number(usize, usize),
    Duplicate(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        any::<usize>().prop_map(Mutation::Cut),
        (any::<usize>(), any::<usize>(), 0usize..64)
            .prop_map(|(a, b, n)| Mutation::Splice(a, b, n)),
        (any::<usize>(), 0usize..EXTREMES.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
        (any::<usize>(), 0usize..256).prop_map(|(i, n)| Mutation::Duplicate(i, n)),
    ]
}

fn apply(mut doc: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let len = doc.len().max(1);
    match *m {
        Mutation::Flip(i, b) => {
            if !doc.is_empty() {
                doc[i % len] = b;
            }
        }
        Mutation::Cut(i) => doc.truncate(i % len),
        Mutation::Splice(a, b, n) => {
            let (a, b) = (a % len, b % len);
            let piece: Vec<u8> = doc[b..(b + n).min(doc.len())].to_vec();
            doc.splice(a..a, piece);
        }
        Mutation::Number(i, k) => {
            // Replace the first number at or after i by an extreme one.
            let start = (i % len..doc.len()).find(|&j| doc[j].is_ascii_digit());
            if let Some(s) = start {
                let end = (s..doc.len())
                    .find(|&j| !(doc[j].is_ascii_digit() || b".eE+-".contains(&doc[j])))
                    .unwrap_or(doc.len());
                doc.splice(s..end, EXTREMES[k].bytes());
            }
        }
        Mutation::Duplicate(i, n) => {
            let i = i % len;
            let piece: Vec<u8> = doc[i..(i + n).min(doc.len())].to_vec();
            doc.splice(i..i, piece);
        }
    }
    doc
}

fn check(bytes: &[u8]) -> Result<(), TestCaseError> {
    let limits = Limits::default();
    let pointers = |e: excavator_dyn::error::InputError| {
        e.violations()
            .into_iter()
            .all(|v| v.pointer.is_empty() || v.pointer.starts_with('/'))
    };
    if let Err(e) = pipeline::prepare_bytes(bytes, &limits) {
        prop_assert!(pointers(e));
    }
    if let Err(e) = sweep::prepare(bytes, &limits, None) {
        prop_assert!(pointers(e));
    }
    if let Err(e) = measure::PreparedMeasurement::parse(bytes, &limits) {
        prop_assert!(pointers(e));
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 20_000, .. ProptestConfig::default() })]

    #[test]
    fn mutated_requests_never_panic(seed in 0usize..SEEDS.len(), muts in prop::collection::vec(mutation(), 1..6)) {
        let doc = muts.iter().fold(SEEDS[seed].as_bytes().to_vec(), apply);
        check(&doc)?;
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        check(&bytes)?;
    }
}
