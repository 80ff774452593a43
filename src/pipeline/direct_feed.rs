//! The direct integration on a thread of its own, beside the rest of the run.
//!
//! The direct method is the run's longest stage and depends on nothing the other stages
//! compute: only on the system, y0 and the settings. So it integrates on a scoped thread
//! while the run's own thread analyses, samples the exact and classical solutions,
//! accumulates the indicators and writes the output; its samples (their displacements)
//! cross over in chunks of at most one sample batch through a bounded channel, so memory
//! stays constant. The run's thread takes them in order, exactly as it took them from the
//! integrator's callback before: same samples, same order, same events.
//!
//! Stopping: when the run's thread stops taking samples (the client went away, the wall
//! time passed, another stage failed) it drops the receiving end; the integrator's next
//! sample then finds no one to hand it to and stops the integration (`SolveError::Stopped`).
//! The thread is joined before the run returns.

use super::placement::{self, Placed};
use super::{SampleBatch, SAMPLE_BATCH_MAX_WAIT_S};
use crate::model::{DirectSettings, Sampling};
use crate::solutions::direct::{self, DirectStats};
use crate::solutions::SolveError;
use crate::system::LinearSystem;
use std::ops::ControlFlow;
use std::panic::resume_unwind;
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::{Duration, Instant};

/// Chunks in flight between the two threads beyond the one each holds.
const CHANNEL_CHUNKS: usize = 2;

/// Consecutive direct samples: their index, times and displacements (n per sample).
struct Chunk {
    first: usize,
    t: Vec<f64>,
    q: Vec<f64>,
}

/// How the integration ended, and the seconds it computed (its time blocked on a full
/// channel, waiting for the run's thread, not counted).
struct Finished {
    result: Result<DirectStats, SolveError>,
    busy_s: f64,
}

/// A direct integration running on its own thread.
pub(super) struct Feed<'scope> {
    n: usize,
    rx: Receiver<Chunk>,
    handle: ScopedJoinHandle<'scope, Finished>,
    /// The run's thread keeps off the direct thread's CPU until the join (`placement`).
    placed: Placed,
}

/// Start the direct integration of `sys` on a thread of `scope`; `None` when no thread is
/// to be had (the caller then integrates in line).
pub(super) fn start<'scope, 'env>(
    scope: &'scope Scope<'scope, 'env>,
    sys: &'env LinearSystem,
    y0: &'env [f64],
    settings: &'env DirectSettings,
    sampling: &'env Sampling,
    max_steps: usize,
) -> Option<Feed<'scope>> {
    let n = sys.dofs();
    let capacity = SampleBatch::capacity_for(n);
    let (tx, rx) = mpsc::sync_channel(CHANNEL_CHUNKS);
    let (handle, placed) = placement::spawn_beside(placement::spread(), || {
        std::thread::Builder::new()
            .name("direct".into())
            .spawn_scoped(scope, move || {
                produce(sys, y0, settings, sampling, max_steps, capacity, tx)
            })
    });
    Some(Feed {
        n,
        rx,
        handle: handle.ok()?,
        placed,
    })
}

/// The integration, its samples sent a chunk at a time: when the chunk is full, at the last
/// sample, or [`SAMPLE_BATCH_MAX_WAIT_S`] after its first sample (a slow integration still
/// streams). What is left when the integration ends, early or not, is sent before it.
fn produce(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    capacity: usize,
    tx: SyncSender<Chunk>,
) -> Finished {
    let n = sys.dofs();
    let count = sampling.count();
    let started = Instant::now();
    let max_wait = Duration::from_secs_f64(SAMPLE_BATCH_MAX_WAIT_S);
    let mut waiting = Duration::ZERO;
    let new_chunk = |first: usize| Chunk {
        first,
        t: Vec::with_capacity(capacity),
        q: Vec::with_capacity(capacity * n),
    };
    let mut chunk = new_chunk(0);
    let mut chunk_started = started;
    let send = |chunk: Chunk, waiting: &mut Duration| {
        let clock = Instant::now();
        let sent = tx.send(chunk);
        *waiting += clock.elapsed();
        sent
    };
    let result = direct::integrate(sys, y0, settings, sampling, max_steps, &mut |k, t, y| {
        let now = Instant::now();
        if chunk.t.is_empty() {
            chunk.first = k;
            chunk_started = now;
        }
        chunk.t.push(t);
        chunk.q.extend_from_slice(&y[..n]);
        let due = chunk.t.len() >= capacity || k + 1 >= count || now - chunk_started >= max_wait;
        if !due {
            return ControlFlow::Continue(());
        }
        let full = std::mem::replace(&mut chunk, new_chunk(k + 1));
        match send(full, &mut waiting) {
            Ok(()) => ControlFlow::Continue(()),
            Err(_) => ControlFlow::Break(()),
        }
    });
    if !chunk.t.is_empty() {
        let _ = send(chunk, &mut waiting);
    }
    Finished {
        result,
        busy_s: (started.elapsed().saturating_sub(waiting)).as_secs_f64(),
    }
}

impl Feed<'_> {
    /// Hand every sample to `on_sample` in order (`Some((k, t_k, q_k))`), and `None` after
    /// each chunk (the run's thread processes what it has buffered); stop taking them at the
    /// first `Break`. Returns the integration's result and its computing seconds.
    ///
    /// # Panics
    /// Again, with the same payload, when the integration panicked.
    #[allow(clippy::type_complexity)]
    pub(super) fn drain(
        self,
        on_sample: &mut dyn FnMut(Option<(usize, f64, Option<&[f64]>)>) -> ControlFlow<()>,
    ) -> (Result<DirectStats, SolveError>, f64) {
        let n = self.n;
        'chunks: for chunk in self.rx.iter() {
            for (i, &t) in chunk.t.iter().enumerate() {
                let q = &chunk.q[n * i..n * (i + 1)];
                if on_sample(Some((chunk.first + i, t, Some(q)))).is_break() {
                    break 'chunks;
                }
            }
            if on_sample(None).is_break() {
                break;
            }
        }
        // The integration stops at its next sample, if it has not finished.
        drop(self.rx);
        let joined = self.handle.join();
        drop(self.placed);
        match joined {
            Ok(f) => (f.result, f.busy_s),
            Err(panic) => resume_unwind(panic),
        }
    }
}
