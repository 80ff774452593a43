//! The direct integration on a thread of its own, beside the rest of the run.
//!
//! The direct method is the run's longest stage and depends on nothing the other stages
//! compute: only on the system, y0 and the settings. So it integrates on a scoped thread
//! while the run's own thread analyses, samples the exact and classical solutions,
//! accumulates the indicators and writes the output; its samples (their displacements)
//! cross over in chunks of at most one sample batch through a bounded channel
//! ([`channel_chunks`]: up to 16 MiB, so that the integration need not wait while the
//! analysis runs), so memory stays constant. The run's thread takes them in order, exactly
//! as it took them from the integrator's callback before: same samples, same order, same
//! events.
//!
//! Stopping: when the run's thread stops taking samples (the client went away, the wall
//! time passed, another stage failed) it drops the receiving end; the integrator's next
//! sample then finds no one to hand it to and stops the integration (`SolveError::Stopped`).
//! An integration that ends sends its result after its last samples, so the run's thread
//! goes on to the summary while the direct thread exits (its stack handed back, 14-260 µs
//! on the project's machine); the scope joins it before the run returns. A run that stops
//! early joins it at once, and so learns a panic's payload.
//!
//! Waiting: a run's thread on a CPU of its own (`placement`: the command line) polls the
//! channel for up to [`POLL_BEFORE_SLEEP`] before it sleeps on it. A sleeping receiver has to
//! be woken by the sender, and in a virtual machine waking a thread whose CPU has gone idle
//! costs the integration, which is the one that wakes it, tens of microseconds at a time
//! (docs/performance.md). Elsewhere (the service) it sleeps at once: its CPUs are shared.

use super::placement::{self, Placed};
use super::{SampleBatch, SAMPLE_BATCH_MAX_WAIT_S};
use crate::model::{DirectSettings, Sampling};
use crate::solutions::direct::{self, DirectStats};
use crate::solutions::SolveError;
use crate::system::LinearSystem;
use std::ops::ControlFlow;
use std::panic::resume_unwind;
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::{Duration, Instant};

/// Bytes of samples the channel holds at most: enough that the integration does not wait
/// while the run's thread is still in the analysis (a 2000-DOF chain's 50 lowest modes
/// take as long as the first half of its integration), and a bound on the run's memory.
const CHANNEL_BYTES: usize = 16 << 20;

/// How long a run's thread with a CPU of its own polls for the next chunk before it sleeps
/// on the channel: twice the time between two of the default run's chunks (~80 µs); a
/// longer wait (a large system's chunk) then costs at most this much polling per chunk.
const POLL_BEFORE_SLEEP: Duration = Duration::from_micros(200);

/// Chunks in flight between the two threads beyond the one each holds: as many as
/// [`CHANNEL_BYTES`] takes, at least 2 and at most 64 (the channel's slots are allocated
/// up front).
fn channel_chunks(n: usize) -> usize {
    (CHANNEL_BYTES / chunk_bytes(n)).clamp(2, 64)
}

/// Bytes of one full chunk of a system of `n` DOFs: its times and displacements.
fn chunk_bytes(n: usize) -> usize {
    8 * (n + 1) * SampleBatch::capacity_for(n)
}

/// Bytes of direct samples a run of `n` DOFs and `samples` samples holds at most between
/// the two threads: the chunks in the channel and the one on each side.
pub fn in_flight_bytes(n: usize, samples: usize) -> usize {
    let chunks = (channel_chunks(n) + 2).min(samples.div_ceil(SampleBatch::capacity_for(n)));
    chunks * chunk_bytes(n)
}

/// Consecutive direct samples: their index, times and displacements (n per sample).
struct Chunk {
    first: usize,
    t: Vec<f64>,
    q: Vec<f64>,
}

/// What crosses the channel: samples, then how the integration ended.
enum Message {
    Chunk(Chunk),
    Done(Finished),
}

/// How the integration ended, the seconds it computed and the seconds it waited, blocked
/// on a full channel, for the run's thread.
#[derive(Clone)]
struct Finished {
    result: Result<DirectStats, SolveError>,
    busy_s: f64,
    waited_s: f64,
}

/// What [`Feed::drain`] returns: how the integration ended, the seconds it computed and
/// the seconds it waited for the run's thread.
pub(super) type Drained = (Result<DirectStats, SolveError>, f64, f64);

/// A direct integration running on its own thread.
pub(super) struct Feed<'scope> {
    n: usize,
    rx: Receiver<Message>,
    handle: ScopedJoinHandle<'scope, Finished>,
    /// The run's thread keeps off the direct thread's CPU until the integration's result
    /// (`placement`).
    placed: Placed,
    /// How long [`Feed::drain`] polls for a message before it sleeps on the channel.
    poll: Duration,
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
    let (tx, rx) = mpsc::sync_channel(channel_chunks(n));
    let (handle, placed) = placement::spawn_beside(placement::spread(), || {
        std::thread::Builder::new()
            .name("direct".into())
            .spawn_scoped(scope, move || {
                produce(sys, y0, settings, sampling, max_steps, capacity, tx)
            })
    });
    let poll = if placed.has_own_cpu() {
        POLL_BEFORE_SLEEP
    } else {
        Duration::ZERO
    };
    Some(Feed {
        n,
        rx,
        handle: handle.ok()?,
        placed,
        poll,
    })
}

/// The next message, or `None` once the sender is gone: polled for up to `poll`, then
/// waited for asleep.
fn next_message<T>(rx: &Receiver<T>, poll: Duration) -> Option<T> {
    if !poll.is_zero() {
        let polling = Instant::now();
        loop {
            match rx.try_recv() {
                Ok(message) => return Some(message),
                Err(TryRecvError::Disconnected) => return None,
                Err(TryRecvError::Empty) if polling.elapsed() >= poll => break,
                Err(TryRecvError::Empty) => (0..64).for_each(|_| std::hint::spin_loop()),
            }
        }
    }
    rx.recv().ok()
}

/// The integration, its samples sent a chunk at a time: when the chunk is full, at the last
/// sample, or [`SAMPLE_BATCH_MAX_WAIT_S`] after its first sample (a slow integration still
/// streams). What is left when the integration ends, early or not, is sent before it, and
/// then how it ended (also returned, for a run's thread that stopped taking messages).
fn produce(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    capacity: usize,
    tx: SyncSender<Message>,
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
        // Only whether it went: a chunk the run's thread no longer takes is dropped.
        let sent = tx.send(Message::Chunk(chunk)).map_err(drop);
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
    let finished = Finished {
        result,
        busy_s: (started.elapsed().saturating_sub(waiting)).as_secs_f64(),
        waited_s: waiting.as_secs_f64(),
    };
    let _ = tx.send(Message::Done(finished.clone()));
    finished
}

impl Feed<'_> {
    /// Hand every sample to `on_sample` in order (`Some((k, t_k, q_k))`), and `None` after
    /// each chunk (the run's thread processes what it has buffered); stop taking them at the
    /// first `Break`. Returns the integration's result, its computing seconds and its
    /// seconds waiting for the run's thread.
    ///
    /// # Panics
    /// Again, with the same payload, when the integration panicked.
    #[allow(clippy::type_complexity)]
    pub(super) fn drain(
        self,
        on_sample: &mut dyn FnMut(Option<(usize, f64, Option<&[f64]>)>) -> ControlFlow<()>,
    ) -> Drained {
        let n = self.n;
        let mut done = None;
        let (rx, poll) = (&self.rx, self.poll);
        'chunks: for message in std::iter::from_fn(|| next_message(rx, poll)) {
            let chunk = match message {
                Message::Chunk(chunk) => chunk,
                Message::Done(finished) => {
                    done = Some(finished);
                    break;
                }
            };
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
        // With its result in hand the thread is not waited for (it exits now, and the scope
        // joins it); without, it is joined here.
        let finished = done.map_or_else(|| self.handle.join(), Ok);
        drop(self.placed);
        match finished {
            Ok(f) => (f.result, f.busy_s, f.waited_s),
            Err(panic) => resume_unwind(panic),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use std::time::Duration;

    /// The direct integration of two masses on springs with dampers, sampled every 5 ms up
    /// to `t_end_s`, fed to `take` (chunks of 64 samples).
    fn feed<R>(t_end_s: f64, take: impl for<'s> FnOnce(Feed<'s>, &Sampling) -> R) -> R {
        let sys = LinearSystem {
            sparse: None,
            coordinates: vec!["a".into(), "b".into()],
            m: DMatrix::from_row_slice(2, 2, &[10.0, 0.0, 0.0, 2.0]),
            f: DMatrix::from_row_slice(2, 2, &[30.0, -5.0, -5.0, 5.0]),
            k: DMatrix::from_row_slice(2, 2, &[3e4, -1e4, -1e4, 1e4]),
        };
        let y0 = [0.01, -0.02, 0.0, 0.0];
        let settings = DirectSettings::default();
        let sampling = Sampling {
            t_end_s,
            interval_s: 0.005,
        };
        std::thread::scope(|scope| {
            let feed = start(scope, &sys, &y0, &settings, &sampling, 10_000_000).unwrap();
            take(feed, &sampling)
        })
    }

    /// A run whose samples fit in [`CHANNEL_BYTES`] is integrated to its end while the
    /// run's thread takes none (as while it computes the modes): the integration never
    /// waits for the analysis. The samples then arrive all, in order.
    #[test]
    fn the_integration_does_not_wait_for_a_busy_run_thread() {
        feed(10.0, |feed, sampling| {
            let count = sampling.count();
            assert!(count.div_ceil(SampleBatch::capacity_for(2)) > 30);
            assert!(in_flight_bytes(2, count) < CHANNEL_BYTES);
            let waited = Instant::now();
            while !feed.handle.is_finished() {
                assert!(
                    waited.elapsed() < Duration::from_secs(10),
                    "the integration is still waiting for the run's thread"
                );
                std::thread::sleep(Duration::from_millis(1));
            }
            let mut seen = Vec::new();
            let (result, busy_s, waited_s) = feed.drain(&mut |s| {
                if let Some((k, t, q)) = s {
                    assert_eq!(q.map(<[f64]>::len), Some(2));
                    seen.push((k, t));
                }
                ControlFlow::Continue(())
            });
            assert!(result.is_ok() && busy_s > 0.0);
            // It sent every chunk into the channel without blocking.
            assert!(waited_s < 0.5, "waited {waited_s} s");
            assert_eq!(seen.len(), count);
            assert!(seen
                .iter()
                .enumerate()
                .all(|(i, &(k, t))| k == i && t == sampling.time(i)));
        });
    }

    /// Beyond what the channel holds, the integration waits for the run's thread, and says
    /// how long: here a run's thread that takes nothing for a second.
    #[test]
    fn the_integration_reports_its_wait_for_the_run_thread() {
        feed(60.0, |feed, sampling| {
            let chunks = sampling.count().div_ceil(SampleBatch::capacity_for(2));
            assert!(chunks > channel_chunks(2) + 2);
            std::thread::sleep(Duration::from_secs(1));
            let mut taken = 0;
            let (result, _, waited_s) = feed.drain(&mut |s| {
                taken += usize::from(s.is_some());
                ControlFlow::Continue(())
            });
            assert!(result.is_ok());
            assert_eq!(taken, sampling.count());
            assert!((0.5..60.0).contains(&waited_s), "waited {waited_s} s");
        });
    }

    /// A run's thread that stops taking samples stops the integration, and learns so from
    /// the thread it joins: no result comes through the channel then.
    #[test]
    fn a_run_thread_that_stops_taking_samples_stops_the_integration() {
        feed(60.0, |feed, _| {
            let mut taken = 0;
            let (result, _, _) = feed.drain(&mut |s| {
                taken += usize::from(s.is_some());
                if taken < 10 {
                    ControlFlow::Continue(())
                } else {
                    ControlFlow::Break(())
                }
            });
            assert_eq!(taken, 10);
            assert_eq!(result, Err(SolveError::Stopped));
        });
    }

    /// Polling hands over the same samples, in the same order, as sleeping on the channel;
    /// a run's thread without a CPU of its own (no spread asked for, as in the service)
    /// sleeps at once.
    #[test]
    fn a_polling_run_thread_takes_the_same_samples() {
        assert!(!placement::spread());
        let (result, _, _) = feed(0.01, |feed, _| {
            assert_eq!(feed.poll, Duration::ZERO);
            feed.drain(&mut |_| ControlFlow::Continue(()))
        });
        assert!(result.is_ok());
        let take = |poll: Duration| {
            feed(10.0, |mut feed, _| {
                feed.poll = poll;
                let mut seen = Vec::new();
                let (result, _, _) = feed.drain(&mut |s| {
                    if let Some((k, t, q)) = s {
                        seen.push((k, t, q.map(<[f64]>::to_vec)));
                    }
                    ControlFlow::Continue(())
                });
                (result, seen)
            })
        };
        let (slept, polled) = (take(Duration::ZERO), take(POLL_BEFORE_SLEEP));
        assert!(slept.0.is_ok() && polled.0.is_ok());
        assert_eq!(slept.1.len(), 2001);
        assert_eq!(slept.1, polled.1);
    }

    /// A message later than the poll still arrives (the receiver then sleeps on the
    /// channel), and a sender that goes away ends the polling at once, not after it.
    #[test]
    fn the_poll_ends_in_a_sleep_or_when_the_sender_is_gone() {
        let (tx, rx) = mpsc::sync_channel(1);
        let late = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            tx.send(7).unwrap();
        });
        assert_eq!(next_message(&rx, Duration::from_millis(1)), Some(7));
        late.join().unwrap();
        assert_eq!(next_message(&rx, Duration::from_millis(1)), None);

        let (tx, rx) = mpsc::sync_channel::<u8>(1);
        let gone = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(10));
            drop(tx);
        });
        let polling = Instant::now();
        assert_eq!(next_message(&rx, Duration::from_secs(60)), None);
        assert!(
            polling.elapsed() < Duration::from_secs(10),
            "polled on after the sender was gone"
        );
        gone.join().unwrap();
    }

    /// The bound holds for every size: at most [`CHANNEL_BYTES`] in the channel, plus the
    /// chunk on either side; and it holds what the channel is sized for: a whole default
    /// run (2001 samples of 6 DOF), a whole 2000-DOF chain (101 samples), 64 samples of
    /// 20 000 DOF.
    #[test]
    fn samples_in_flight_stay_within_their_bound() {
        for (n, samples, held) in [(6, 2001, 2001), (2000, 101, 101), (20_000, 101, 64)] {
            assert!(in_flight_bytes(n, samples) >= 8 * n * held, "{n} DOFs");
        }
        for n in [1, 6, 64, 2000, 20_000, 200_000] {
            for samples in [1, 100, 2001, 1_000_000] {
                let bytes = in_flight_bytes(n, samples);
                let chunk = chunk_bytes(n);
                assert!(
                    bytes <= CHANNEL_BYTES.max(2 * chunk) + 2 * chunk,
                    "{n} DOFs, {samples}"
                );
                assert!(bytes <= (samples.div_ceil(SampleBatch::capacity_for(n))) * chunk_bytes(n));
            }
        }
    }
}
