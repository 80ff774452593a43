//! Cost estimates of a request, known from its parsed form before anything is assembled:
//! what the transport reserves of its preparation memory budget, and what a sweep's cases
//! add up to against `max_sweep_cost`.

use crate::model::{Model, RunRequest};

/// Degrees of freedom the model will have once assembled.
pub fn dofs(request: &RunRequest) -> usize {
    match &request.model {
        Model::Excavator(_) => crate::assembly::excavator::COORDINATES.len(),
        Model::Matrices(m) => m.coordinates.len(),
    }
}

/// Bytes to parse a body of `len` bytes (the parsed document and its copies).
pub fn parse_bytes(len: usize) -> usize {
    len.saturating_mul(16).saturating_add(64 << 10)
}

/// Bytes to validate and assemble a model of `n` DOFs: M, F, K dense (3·8·n²), the
/// factorizations and copies validation makes of M (about as much again).
pub fn assembly_bytes(n: usize) -> usize {
    n.saturating_mul(n)
        .saturating_mul(48)
        .saturating_add(64 << 10)
}

/// The work of one run of `n` DOFs with `samples` output samples: n³ for its
/// eigensolution, samples·n² for its sampling.
pub fn run_cost(n: usize, samples: usize) -> f64 {
    let n = n as f64;
    n * n * n + samples as f64 * n * n
}
