//! `POST /v1/sweeps` (and `excavator-dyn sweep`) before any case runs: `sweep::prepare`
//! parses the sweep, fills the base request's defaults, counts the cases against
//! `max_sweep_cases`, expands lists and ranges, sets every pointer in a copy of the base and
//! prepares every case of the shard. Never panics; refusals are well-formed; an accepted
//! sweep holds exactly its shard's cases, in order, each a valid run.
#![no_main]

use excavator_dyn::sweep;
use excavator_dyn_fuzz::{check_refusal, check_round_trip, check_sweep, limits};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = limits();
    match sweep::prepare(data, &limits, None) {
        Ok(s) => {
            check_sweep(&s, &limits);
            if let Some((_, _, first)) = s.cases.first() {
                check_round_trip(first, &limits);
            }
        }
        Err(e) => check_refusal(&e),
    }
});
