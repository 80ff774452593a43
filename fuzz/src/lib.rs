//! Invariants shared by the fuzz targets. Each check panics (a libFuzzer crash) when a
//! parsed, validated request breaks a promise the rest of the program relies on, or when a
//! refusal is not a well-formed problem document.
//!
//! Nothing here integrates in time or computes modes: the targets stop at what the HTTP
//! handlers do before the response stream starts (parse, validate, assemble).

use axum::response::IntoResponse;
use excavator_dyn::error::InputError;
use excavator_dyn::measure::{PreparedMeasurement, Series, CHANNELS};
use excavator_dyn::model::Limits;
use excavator_dyn::pipeline::{self, Prepared};
use excavator_dyn::problem::Problem;
use excavator_dyn::service::error::ApiError;
use excavator_dyn::sweep::PreparedSweep;
use std::sync::OnceLock;

/// The limits in force in the targets: the service's defaults, except a sweep may expand
/// to 16 cases rather than 1 000 (each case is one more full prepare of the base request, so
/// the default would make a single input cost up to a thousand iterations; the counting and
/// the refusal above the limit are the same code either way).
pub fn limits() -> Limits {
    Limits {
        max_sweep_cases: 16,
        ..Limits::default()
    }
}

/// Whether the check `name` is switched off by `FUZZ_SKIP_CHECKS` (comma-separated names):
/// a way to go on fuzzing past a known, reported bug until it is fixed. Names: `m-definite`.
pub fn skipped(name: &str) -> bool {
    static SKIP: OnceLock<Vec<String>> = OnceLock::new();
    SKIP.get_or_init(|| {
        std::env::var("FUZZ_SKIP_CHECKS")
            .unwrap_or_default()
            .split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect()
    })
    .iter()
    .any(|s| s == name)
}

/// A JSON pointer as RFC 6901 writes it: empty, or `/`-separated tokens in which `~` only
/// appears as `~0` or `~1`.
pub fn check_pointer(pointer: &str) {
    assert!(
        pointer.is_empty() || pointer.starts_with('/'),
        "pointer {pointer:?} neither empty nor starting with /"
    );
    let b = pointer.as_bytes();
    for (i, &c) in b.iter().enumerate() {
        if c == b'~' {
            assert!(
                matches!(b.get(i + 1), Some(b'0') | Some(b'1')),
                "pointer {pointer:?} has a bare ~ at byte {i}"
            );
        }
    }
}

/// A refusal: at least one violation, every pointer well formed, a 400 for malformed JSON
/// and a 422 otherwise, and the HTTP response is built as the handler builds it.
pub fn check_refusal(e: &InputError) {
    let violations = e.violations();
    assert!(!violations.is_empty(), "a refusal without a reason: {e:?}");
    for v in &violations {
        check_pointer(&v.pointer);
        assert!(!v.detail.is_empty(), "a violation without detail: {e:?}");
    }
    let problem = Problem::from(e);
    let expected = if matches!(e, InputError::Malformed { .. }) {
        400
    } else {
        422
    };
    assert_eq!(problem.status, expected, "{e:?}");
    assert_eq!(problem.errors, violations);
    serde_json::to_vec(&problem).expect("a problem document serializes");
    let response = ApiError::from(e.clone()).into_response();
    assert_eq!(response.status().as_u16(), expected);
}

/// A prepared run: what the stream and the numerics take for granted.
pub fn check_prepared(p: &Prepared, limits: &Limits) {
    let sys = &p.assembled.system;
    let n = p.coordinates().len();
    assert_eq!(sys.dofs(), n);
    assert!(n >= 1 && n <= limits.max_dofs, "{n} DOFs accepted");
    assert_eq!(
        p.y0.len(),
        2 * n,
        "y0 has {} entries for {n} DOFs",
        p.y0.len()
    );
    assert!(
        p.y0.iter().all(|v| v.is_finite()),
        "non-finite y0 {:?}",
        p.y0
    );
    for (i, name) in p.coordinates().iter().enumerate() {
        assert!(!name.is_empty(), "empty coordinate name");
        assert!(
            !p.coordinates()[..i].contains(name),
            "duplicate coordinate {name:?}"
        );
        assert_eq!(sys.index_of(name), Some(i));
    }
    for (what, m) in [("M", &sys.m), ("F", &sys.f), ("K", &sys.k)] {
        assert_eq!((m.nrows(), m.ncols()), (n, n), "{what} is not {n}×{n}");
        assert!(
            m.iter().all(|v| v.is_finite()),
            "{what} has a non-finite entry"
        );
    }
    assert!(
        skipped("m-definite") || sys.m.clone().cholesky().is_some(),
        "an accepted model whose M is not positive definite: {}",
        sys.m
    );
    let s = &p.request.sampling;
    assert!(
        s.t_end_s > 0.0 && s.t_end_s <= limits.max_t_end_s,
        "t_end {}",
        s.t_end_s
    );
    assert!(
        s.interval_s >= limits.min_interval_s && s.interval_s <= s.t_end_s,
        "interval {} for t_end {}",
        s.interval_s,
        s.t_end_s
    );
    let samples = p.samples();
    assert!(
        samples >= 1 && samples <= limits.max_samples,
        "{samples} samples accepted (max_samples = {})",
        limits.max_samples
    );
    assert!(s.time(samples - 1) <= s.t_end_s * (1.0 + 1e-9));
    let d = &p.request.direct;
    assert!(d.rtol > 0.0 && d.rtol <= 0.1 && d.atol > 0.0 && d.atol.is_finite());
    assert!((0.0..=1.0).contains(&d.rho_inf));
    assert!(p.request.damping_threshold > 0.0 && p.request.damping_threshold < 1.0);
    let hash = p
        .request_hash
        .strip_prefix("sha256:")
        .expect("sha256: prefix");
    assert!(hash.len() == 64 && hash.bytes().all(|c| c.is_ascii_hexdigit()));
}

/// The canonical form of an accepted request (what its hash is taken of, and what a sweep
/// re-parses for every case) is itself accepted, as the same run.
pub fn check_round_trip(p: &Prepared, limits: &Limits) {
    let canonical = serde_json::to_vec(&p.request).expect("an accepted request serializes");
    let again = match pipeline::prepare_bytes(&canonical, limits) {
        Ok(again) => again,
        Err(e) => panic!(
            "the canonical form of an accepted request is refused: {e:?}\n{}",
            String::from_utf8_lossy(&canonical)
        ),
    };
    assert_eq!(
        again.request, p.request,
        "the request changes on a round trip"
    );
    assert_eq!(
        again.request_hash, p.request_hash,
        "the hash changes on a round trip"
    );
    assert_eq!(again.coordinates(), p.coordinates());
    assert_eq!(again.y0, p.y0);
}

/// A prepared sweep: the cases of its shard, in order, each a valid run.
pub fn check_sweep(s: &PreparedSweep, limits: &Limits) {
    let h = &s.header;
    assert_eq!(h.cases, s.indices().len());
    assert!(h.total_cases >= 1 && h.total_cases <= limits.max_sweep_cases);
    match h.shard {
        None => assert_eq!(h.cases, h.total_cases),
        Some(sh) => {
            assert!(
                sh.count >= 1 && sh.index < sh.count,
                "shard {sh:?} accepted"
            );
            assert!(h.cases <= h.total_cases);
        }
    }
    let mut last = None;
    for index in s.indices().iter().copied() {
        let (values, prepared) = s.prepare_case(index).expect("a validated case prepares");
        assert!(index < h.total_cases);
        assert!(last.is_none_or(|l| l < index), "cases out of order");
        last = Some(*index);
        if let Some(sh) = h.shard {
            assert_eq!(
                index % sh.count,
                sh.index,
                "case {index} is not in shard {sh:?}"
            );
        }
        let keys: Vec<&String> = values.keys().collect();
        let pointers: Vec<&String> = h.pointers.iter().collect();
        assert_eq!(keys, pointers, "case {index} does not set every pointer");
        check_prepared(&prepared, limits);
    }
}

/// A validated series: at least two rows, time increasing, every column as long as `t`,
/// every value finite, only known channels.
pub fn check_series(s: &Series) {
    assert!(s.t.len() >= 2, "a series of {} rows accepted", s.t.len());
    assert!(s.t.iter().all(|v| v.is_finite()));
    assert!(
        s.t.windows(2).all(|w| w[1] > w[0]),
        "time does not increase"
    );
    for (name, col) in &s.channels {
        assert!(
            CHANNELS.contains(&name.as_str()),
            "unknown channel {name:?} accepted"
        );
        assert_eq!(col.len(), s.t.len(), "column {name} is ragged");
        assert!(
            col.iter().all(|v| v.is_finite()),
            "column {name} not finite"
        );
    }
}

/// A prepared measurement: its series, its sensor geometry, its coordinates.
pub fn check_measurement(m: &PreparedMeasurement, limits: &Limits) {
    check_series(&m.series);
    assert!(m.series.t.len() <= limits.max_samples);
    assert!(m.a1.is_finite());
    assert!(
        m.footprint.is_finite() && m.footprint > 0.0,
        "footprint {}",
        m.footprint
    );
    let coords = m.coordinates();
    let has = |c: &str| m.series.channels.contains_key(c);
    let expected =
        2 * has("c1") as usize + ["c2", "c3", "c4", "c5"].iter().filter(|c| has(c)).count();
    assert_eq!(coords.len(), expected, "{coords:?}");
}
