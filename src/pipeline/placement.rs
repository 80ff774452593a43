//! Where the direct thread runs: beside the run's thread, on a CPU of its own, when the
//! process analyses one system (the command line).
//!
//! A run computes on two threads at once (see `direct_feed`): the direct integration, and
//! the run's own stages. Left to the scheduler, a virtual machine that packs tasks onto few
//! virtual CPUs (as this project's machines do) keeps both on one CPU, taking turns, while
//! the other CPU idles: the direct integration then waits for the run's thread at every
//! hand-over, and the two threads' work adds up on the critical path. A process that runs
//! one system therefore asks for the spread ([`spread_direct_thread`]): the direct thread gets
//! a CPU of its own among those the process may use, and the run's thread keeps off that CPU
//! until the direct thread ends. The service does not: its runs share the CPUs among
//! themselves, and the scheduler places them. The measurements are in
//! docs/performance.md.
//!
//! The spread is set through the CPU affinity masks, by inheritance: the run's thread narrows
//! its own mask to the CPU it runs on, starts the thread (which inherits that mask), and
//! moves itself to the rest of its mask. The new thread then has that CPU to itself at once,
//! and only the run's thread migrates, once. (Narrowing the run's thread to another CPU
//! first, starting the thread there and coming back moved it twice, and the new thread
//! waited for both moves; docs/performance.md.) A process that may use one CPU only, a
//! failed call, or another operating system: the thread is started as it would be otherwise.

use std::sync::atomic::{AtomicBool, Ordering};

static SPREAD: AtomicBool = AtomicBool::new(false);

/// For a process that analyses one system (the command line): start every later run's
/// direct thread on a CPU of its own.
pub fn spread_direct_thread() {
    SPREAD.store(true, Ordering::Relaxed);
}

/// While alive, the run's thread keeps off the direct thread's CPU; dropped (once the direct
/// thread has handed over its result, or been joined), the thread's own mask is back as it
/// was.
pub(super) struct Placed {
    #[cfg(target_os = "linux")]
    restore: Option<linux::CpuSet>,
}

impl Placed {
    /// Whether the run's thread has a CPU to itself beside the direct thread's (the spread
    /// took effect): what it spends waiting there is taken from no one.
    pub(super) fn has_own_cpu(&self) -> bool {
        #[cfg(target_os = "linux")]
        return self.restore.is_some();
        #[cfg(not(target_os = "linux"))]
        false
    }
}

impl Drop for Placed {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        if let Some(mask) = &self.restore {
            linux::set_own(mask);
        }
    }
}

/// Whether the process asked for the spread.
pub(super) fn spread() -> bool {
    SPREAD.load(Ordering::Relaxed)
}

/// Call `spawn` (which starts one thread) so that, with `spread` and two CPUs to use, the new
/// thread has the calling thread's CPU to itself and the calling thread moves to another.
pub(super) fn spawn_beside<T>(spread: bool, spawn: impl FnOnce() -> T) -> (T, Placed) {
    #[cfg(not(target_os = "linux"))]
    let _ = spread;
    #[cfg(target_os = "linux")]
    if spread {
        if let Some((restore, here)) = linux::narrow_to_this_cpu() {
            let spawned = spawn();
            // The run's thread: everything it had but the new thread's CPU; if it cannot
            // move, its whole mask again (the two threads are not kept on one CPU).
            let mut rest = restore.clone();
            rest.clear(here);
            let moved = linux::set_own(&rest);
            if !moved {
                linux::set_own(&restore);
            }
            return (
                spawned,
                Placed {
                    restore: moved.then_some(restore),
                },
            );
        }
    }
    (
        spawn(),
        Placed {
            #[cfg(target_os = "linux")]
            restore: None,
        },
    )
}

#[cfg(target_os = "linux")]
mod linux {
    /// A thread's CPU affinity mask.
    #[derive(Clone)]
    pub(super) struct CpuSet(libc::cpu_set_t);

    const SIZE: usize = std::mem::size_of::<libc::cpu_set_t>();

    impl CpuSet {
        fn empty() -> Self {
            // SAFETY: `cpu_set_t` is a plain array of integers; all zeros is the empty set.
            CpuSet(unsafe { std::mem::zeroed() })
        }
        fn contains(&self, cpu: usize) -> bool {
            // SAFETY: `cpu` is below CPU_SETSIZE (checked first), the bound the macro's
            // bit index needs.
            cpu < libc::CPU_SETSIZE as usize && unsafe { libc::CPU_ISSET(cpu, &self.0) }
        }
        fn insert(&mut self, cpu: usize) {
            if cpu < libc::CPU_SETSIZE as usize {
                // SAFETY: as in `contains`.
                unsafe { libc::CPU_SET(cpu, &mut self.0) }
            }
        }
        pub(super) fn clear(&mut self, cpu: usize) {
            if cpu < libc::CPU_SETSIZE as usize {
                // SAFETY: as in `contains`.
                unsafe { libc::CPU_CLR(cpu, &mut self.0) }
            }
        }
        pub(super) fn cpus(&self) -> impl Iterator<Item = usize> + '_ {
            (0..libc::CPU_SETSIZE as usize).filter(|&c| self.contains(c))
        }
    }

    /// The calling thread's mask (empty if it cannot be read: no other CPU is then found, and
    /// nothing is narrowed).
    pub(super) fn own() -> CpuSet {
        let mut set = CpuSet::empty();
        // SAFETY: the pointer is to a live `cpu_set_t` of the size passed; pid 0 is the
        // calling thread.
        if unsafe { libc::sched_getaffinity(0, SIZE, &mut set.0) } != 0 {
            return CpuSet::empty();
        }
        set
    }

    pub(super) fn set_own(set: &CpuSet) -> bool {
        // SAFETY: as in `own`; the kernel only reads the set.
        unsafe { libc::sched_setaffinity(0, SIZE, &set.0) == 0 }
    }

    /// Narrow the calling thread to the CPU it runs on, when its mask allows another one to
    /// move to. Returns the mask it had and that CPU, or `None` (nothing changed) when there
    /// is no other CPU.
    pub(super) fn narrow_to_this_cpu() -> Option<(CpuSet, usize)> {
        let mask = own();
        // SAFETY: no arguments; returns the CPU the calling thread runs on, or -1.
        let here = usize::try_from(unsafe { libc::sched_getcpu() }).ok()?;
        if !mask.contains(here) || mask.cpus().all(|c| c == here) {
            return None;
        }
        let mut one = CpuSet::empty();
        one.insert(here);
        set_own(&one).then_some((mask, here))
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// The new thread runs on a CPU of its own, the caller keeps off it while the guard
    /// lives, and the caller's mask is the same as before once the guard drops.
    #[test]
    fn the_direct_thread_gets_a_cpu_of_its_own_and_the_mask_comes_back() {
        let before: Vec<usize> = linux_cpus(&linux::own());
        std::thread::spawn(move || {
            let start = linux_cpus(&linux::own());
            let (handle, placed) =
                spawn_beside(true, || std::thread::spawn(|| linux_cpus(&linux::own())));
            let theirs = handle.join().unwrap();
            let ours = linux_cpus(&linux::own());
            assert_eq!(placed.has_own_cpu(), start.len() >= 2);
            drop(placed);
            let after = linux_cpus(&linux::own());
            assert_eq!(after, start, "the mask is restored");
            if start.len() >= 2 {
                assert_eq!(theirs.len(), 1, "the new thread has one CPU: {theirs:?}");
                assert!(!ours.contains(&theirs[0]), "{ours:?} keeps off {theirs:?}");
                assert_eq!(ours.len() + 1, start.len());
            } else {
                assert_eq!(theirs, start);
            }
            // Without the spread nothing is narrowed.
            let (handle, placed) =
                spawn_beside(false, || std::thread::spawn(|| linux_cpus(&linux::own())));
            assert_eq!(handle.join().unwrap(), start);
            assert_eq!(linux_cpus(&linux::own()), start);
            assert!(!placed.has_own_cpu());
            drop(placed);
        })
        .join()
        .unwrap();
        assert_eq!(linux_cpus(&linux::own()), before);
    }

    fn linux_cpus(set: &linux::CpuSet) -> Vec<usize> {
        set.cpus().collect()
    }
}
