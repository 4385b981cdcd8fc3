//! Spreading the runs of an experiment over threads. Each thread steps its own batch and pulls
//! runs from a shared counter, so a fast thread takes more runs; results do not depend on who
//! ran what.

use super::batch::{self, RunQueue};
use super::{Experiment, Sink};
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};

/// Environments a thread steps in lockstep unless told otherwise.
pub const DEFAULT_BATCH: usize = 64;

/// Hands out the runs of a range, once each, to any number of threads.
#[derive(Debug)]
pub struct RangeQueue {
    next: AtomicU64,
    end: u64,
}

impl RangeQueue {
    pub fn new(runs: Range<u64>) -> RangeQueue {
        RangeQueue {
            next: AtomicU64::new(runs.start),
            end: runs.end,
        }
    }
}

impl RunQueue for RangeQueue {
    fn next_run(&self) -> Option<u64> {
        let run = self.next.fetch_add(1, Ordering::Relaxed);
        (run < self.end).then_some(run)
    }
}

/// Runs `runs` on the calling thread.
pub fn run_serial(exp: &Experiment, runs: Range<u64>, sink: &mut impl Sink) {
    batch::run(exp, DEFAULT_BATCH, &RangeQueue::new(runs), sink);
}

/// Runs `runs` on `threads` threads, `batch` environments each; returns one sink per thread.
pub fn run_threads<S: Sink + Send>(
    exp: &Experiment,
    runs: Range<u64>,
    threads: usize,
    batch: usize,
    make_sink: impl Fn() -> S + Sync,
) -> Vec<S> {
    let queue = RangeQueue::new(runs);
    let threads = threads.max(1);
    if threads == 1 {
        let mut sink = make_sink();
        batch::run(exp, batch, &queue, &mut sink);
        return vec![sink];
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut sink = make_sink();
                    batch::run(exp, batch, &queue, &mut sink);
                    sink
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("an engine thread panicked"))
            .collect()
    })
}
