//! Cost estimates of a request, known from its parsed form before anything is assembled:
//! what the transport reserves of its preparation memory budget, what a sweep's cases
//! add up to against `max_sweep_cost`, and what one run will need ([`estimate`]), which
//! [`admit`] holds against `max_run_memory_bytes` and `max_wall_time_s` before any work.

use crate::error::{InputError, Violation};
use crate::model::matrices::Matrix;
use crate::model::{DirectMethod, Limits, Model, RunRequest};
use schemars::JsonSchema;
use serde::Serialize;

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

/// Non-zeros of M, F and K of `request` (of `n` DOFs) as sent.
fn request_nonzeros(request: &RunRequest, n: usize) -> usize {
    match &request.model {
        Model::Excavator(_) => 3 * n * n,
        Model::Matrices(m) => [&m.m, &m.f, &m.k]
            .iter()
            .map(|x| nonzeros(x, n))
            .fold(0usize, usize::saturating_add),
    }
}

/// Bytes to validate and assemble `request`: [`assembly_bytes`] while the system keeps
/// dense copies, its non-zeros (and a few vectors of n) above
/// [`crate::analysis::dense_copy_max_dofs`], where it is held sparse only.
pub fn request_assembly_bytes(request: &RunRequest) -> usize {
    let n = dofs(request);
    if n <= crate::analysis::dense_copy_max_dofs(request.modes, n) {
        return assembly_bytes(n);
    }
    request_nonzeros(request, n)
        .saturating_mul(48)
        .saturating_add(n.saturating_mul(256))
        .saturating_add(64 << 10)
}

/// The work of one run of `n` DOFs with `samples` output samples: n³ for its
/// eigensolution, samples·n² for its sampling.
pub fn run_cost(n: usize, samples: usize) -> f64 {
    let n = n as f64;
    n * n * n + samples as f64 * n * n
}

/// Peak memory of a dense run per n² [bytes]: the 2n × 2n real state matrix and its
/// complex eigenvectors, their LU factors for the exact solution, M, F, K and the copy the
/// analysis works on. Measured: peak RSS 137 MB at 600 DOF, 387 MB at 1000 DOF (380 n²),
/// plus the copy (24 n²).
const DENSE_BYTES_PER_N2: f64 = 404.0;
/// What every run holds beside its matrices: the process, its buffers, the nonlinear
/// model's state [bytes].
const BASE_BYTES: f64 = (16 << 20) as f64;
/// Seconds of the dense analysis per n³ (normal modes, complex modes, the exact
/// solution's set-up) on one core of the project's 2-core machine: 2000 DOF take 26 s.
const DENSE_SECONDS_PER_N3: f64 = 4e-9;
/// Seconds per sample per n² (the exact solution's 2n × 2n complex product, the
/// classical modal one, the direct method's steps, output) and per sample on their own.
const SAMPLE_SECONDS_PER_N2: f64 = 6e-9;
const SAMPLE_SECONDS: f64 = 2e-6;
/// The partial path (the lowest modes of a large sparse system): seconds per n m² of the
/// Lanczos orthogonalization, bytes per non-zero (the matrices, the sparse factors of the
/// shifted K and of the direct method's Newton matrix, with fill), seconds per word a
/// sample touches.
const PARTIAL_SECONDS_PER_FLOP: f64 = 2e-9;
const PARTIAL_BYTES_PER_NNZ: f64 = 400.0;
const PARTIAL_SAMPLE_SECONDS_PER_WORD: f64 = 1e-8;
/// The nonlinear model's two integrations, per sample (README: 40.7 ms for 2001).
const NONLINEAR_SAMPLE_SECONDS: f64 = 2e-5;

/// What one run is expected to need, from the parsed request alone (returned with a
/// refusal, so that a client sees how far over the limit it is).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Estimate {
    /// How the run would be computed: `dense` (every mode, by dense eigen-decomposition
    /// of the 2n state matrix; memory O(n²), time O(n³)) or `partial` (the lowest k modes
    /// by Lanczos on the sparse matrices and the truncated modal solution; memory
    /// O(nnz + k n), time O(n m²) for a Krylov basis of m ≈ 8k vectors).
    pub path: String,
    /// Degrees of freedom.
    pub dofs: usize,
    /// Non-zeros of M, F and K as sent (a dense matrix counts n²).
    pub nonzeros: usize,
    /// Output samples.
    pub samples: usize,
    /// Peak memory of the run [bytes].
    pub memory_bytes: u64,
    /// Computing time on one core [s]: `analysis_s` + `sampling_s`.
    pub seconds: f64,
    /// The modes and the exact solution's set-up [s].
    pub analysis_s: f64,
    /// The sample loop: every solution at every sample, indicators, output [s].
    pub sampling_s: f64,
    /// The limits it is held against.
    pub max_run_memory_bytes: u64,
    pub max_wall_time_s: f64,
}

fn nonzeros(m: &Matrix, n: usize) -> usize {
    match m {
        Matrix::Dense(_) => n.saturating_mul(n),
        Matrix::Triplets(t) => t.values.len(),
    }
}

/// The estimate of one run of `request` (a linear run; the nonlinear model adds its
/// per-sample cost).
pub fn estimate(request: &RunRequest, limits: &Limits) -> Estimate {
    let n = dofs(request);
    let nnz = request_nonzeros(request, n);
    let samples = request.sampling.count();
    let nf = n as f64;
    let mut per_sample = SAMPLE_SECONDS + SAMPLE_SECONDS_PER_N2 * nf * nf;
    let direct_none = request.direct.method == DirectMethod::None;
    let (path, analysis_s, mut memory) = match crate::analysis::modes_plan(request.modes, n) {
        crate::analysis::ModesPlan::All => (
            "dense",
            DENSE_SECONDS_PER_N3 * nf * nf * nf,
            BASE_BYTES + DENSE_BYTES_PER_N2 * nf * nf,
        ),
        crate::analysis::ModesPlan::Lowest(k) => {
            // The Lanczos basis (m vectors of n) and its orthogonalization, O(n m²); the
            // sparse matrices and factors, O(nnz); the modes, O(k n). Sampling: the
            // truncated solution O(k n) and the direct method's sparse steps O(nnz).
            let m = crate::analysis::lanczos::max_dimension(k, n) as f64;
            let kf = k as f64;
            per_sample = SAMPLE_SECONDS
                + PARTIAL_SAMPLE_SECONDS_PER_WORD * (kf * nf + 10.0 * nnz as f64 + 20.0 * nf);
            (
                "partial",
                PARTIAL_SECONDS_PER_FLOP * nf * m * m,
                BASE_BYTES + PARTIAL_BYTES_PER_NNZ * nnz as f64 + 8.0 * nf * (m + 4.0 * kf + 64.0),
            )
        }
    };
    if direct_none {
        per_sample *= 0.5;
    } else {
        // The direct samples that cross from the integration's thread to the run's.
        memory += crate::pipeline::direct_feed_bytes(n, samples) as f64;
    }
    if request.nonlinear.is_some() {
        per_sample += NONLINEAR_SAMPLE_SECONDS;
    }
    let sampling_s = samples as f64 * per_sample;
    Estimate {
        path: path.into(),
        dofs: n,
        nonzeros: nnz,
        samples,
        memory_bytes: memory.min(u64::MAX as f64) as u64,
        seconds: analysis_s + sampling_s,
        analysis_s,
        sampling_s,
        max_run_memory_bytes: limits.max_run_memory_bytes,
        max_wall_time_s: limits.max_wall_time_s,
    }
}

/// The dense analysis's share of [`Estimate::seconds`] for `n` DOFs: what a stage that
/// cannot report its own progress measures its fraction against.
pub fn dense_analysis_seconds(n: usize) -> f64 {
    DENSE_SECONDS_PER_N3 * (n as f64).powi(3)
}

/// Refuse, before any work, a run whose estimate exceeds the memory limit or the
/// wall-time limit (422, with the estimate).
pub fn admit(request: &RunRequest, limits: &Limits) -> Result<Estimate, InputError> {
    let e = estimate(request, limits);
    let mut violations = Vec::new();
    let mib = |b: u64| b as f64 / f64::from(1 << 20);
    if e.memory_bytes > limits.max_run_memory_bytes {
        violations.push(Violation::new(
            "/model",
            format!(
                "a {} run of {} DOFs needs about {:.0} MiB, more than the limit \
                 max_run_memory_bytes = {} bytes ({:.0} MiB)",
                e.path,
                e.dofs,
                mib(e.memory_bytes),
                limits.max_run_memory_bytes,
                mib(limits.max_run_memory_bytes)
            ),
        ));
    }
    if e.seconds > limits.max_wall_time_s {
        violations.push(Violation::new(
            if e.sampling_s > e.analysis_s {
                "/sampling"
            } else {
                "/model"
            },
            format!(
                "a {} run of {} DOFs and {} samples takes about {:.3e} s, more than the \
                 limit max_wall_time_s = {} s",
                e.path, e.dofs, e.samples, e.seconds, limits.max_wall_time_s
            ),
        ));
    }
    if violations.is_empty() {
        Ok(e)
    } else {
        Err(InputError::Cost {
            violations,
            estimate: Box::new(e),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A 2000-DOF chain on the partial path, 101 samples, with the direct method `method`.
    fn chain_request(method: &str) -> RunRequest {
        let n = 2000;
        let diagonal: Vec<usize> = (0..n).collect();
        let body = json!({
            "model": {
                "kind": "matrices",
                "coordinates": (0..n).map(|i| format!("q{i}")).collect::<Vec<_>>(),
                "M": {"rows": diagonal, "cols": diagonal, "values": vec![1.0; n]},
                "F": {"rows": diagonal, "cols": diagonal, "values": vec![0.5; n]},
                "K": {"rows": diagonal, "cols": diagonal, "values": vec![1e4; n]},
            },
            "initial": {"displacement": {"q0": 0.01}},
            "modes": {"count": 50},
            "sampling": {"t_end_s": 0.5, "interval_s": 0.005},
            "direct": {"method": method},
        });
        RunRequest::parse(body.to_string().as_bytes()).unwrap()
    }

    /// The direct integration may run a whole 2000-DOF run of 101 samples ahead of the
    /// sample loop (pipeline::direct_feed): the estimate holds those displacements too.
    #[test]
    fn the_estimate_counts_the_direct_samples_in_flight() {
        let limits = Limits::default();
        let with = estimate(&chain_request("bdf"), &limits);
        let without = estimate(&chain_request("none"), &limits);
        assert_eq!(with.samples, 101);
        let in_flight = with.memory_bytes - without.memory_bytes;
        assert!(in_flight >= 101 * 2000 * 8, "{in_flight} bytes");
        assert!(in_flight <= 16 << 20, "{in_flight} bytes");
    }
}
