//! `POST /v1/runs`, `/v1/modes` and `/v1/validate` before the stream starts: the body's
//! bytes through `pipeline::prepare_bytes` (parse, validate the settings, assemble M, F, K,
//! resolve the initial state), exactly as the handler calls it. Never panics; a refusal
//! is a well-formed problem document; an accepted run keeps the promises the numerics rely
//! on, and its canonical form (hashed, and re-parsed by sweeps) is accepted as the same run.
#![no_main]

use excavator_dyn::pipeline;
use excavator_dyn_fuzz::{check_prepared, check_refusal, check_round_trip, limits};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = limits();
    match pipeline::prepare_bytes(data, &limits) {
        Ok(p) => {
            check_prepared(&p, &limits);
            check_round_trip(&p, &limits);
        }
        Err(e) => check_refusal(&e),
    }
});
