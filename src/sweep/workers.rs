//! Looking after a coordinator's workers: starting them, reaping those that exit, finding dead
//! and hung ones, putting their jobs back in the queue (`Coordinator::requeue`, the one routine
//! for it) and starting replacements while work remains.

use super::JobKey;
use super::coordinator::WorkerRecord;
use super::serve::{Coordinator, GRACE};
use super::worker;
use crate::ipc;
use anyhow::{Context, bail};
use std::collections::HashSet;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a worker this coordinator starts looks for it before giving up.
const WORKER_FINDS_COORDINATOR: Duration = Duration::from_secs(30);

/// How often the scope's nodes are listed while every worker with a job or a request out is one
/// this coordinator started (whose exit `try_wait` sees at once). Listing opens every node's
/// files: done on every tick, it was a tenth of the coordinator's time.
const LIST_NODES_EVERY: Duration = Duration::from_secs(1);

/// A worker process this coordinator started. Dropping it stops the process, so that no early
/// return or panic of the coordinator leaves workers behind.
pub(super) struct Spawned {
    pub child: Child,
    pub pid: u32,
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            terminate(self.pid);
            let deadline = Instant::now() + GRACE;
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Asks a worker to stop: it abandons its job and leaves shared memory tidy.
pub(super) fn terminate(pid: u32) {
    // SAFETY: plain signal delivery to a child we started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

impl Coordinator<'_> {
    pub(super) fn spawn(&mut self) -> anyhow::Result<()> {
        let (exe, args) = match &self.setup.opts.worker_exe {
            Some(w) => (w.program.clone(), w.args.as_slice()),
            None => (
                std::env::current_exe().context("finding the irlab executable")?,
                &[][..],
            ),
        };
        let child = Command::new(&exe)
            .args(args)
            .arg("worker")
            .arg("--attach")
            .arg(&self.scope.dir)
            // Serving has begun; a worker that finds no coordinator soon finds none ever.
            .arg("--timeout")
            .arg(WORKER_FINDS_COORDINATOR.as_secs().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting a worker ({})", exe.display()))?;
        tracing::debug!(pid = child.id(), "worker started");
        self.work_done.insert(
            child.id() as u64,
            WorkerRecord {
                pid: child.id() as u64,
                spawned: true,
                ..WorkerRecord::default()
            },
        );
        self.children.push(Spawned {
            pid: child.id(),
            child,
        });
        self.workers_started += 1;
        Ok(())
    }

    /// Workers with jobs out whose CPU time has not moved for `SweepOptions::stall_timeout`
    /// are hung (stopped, deadlocked): one of ours is killed (it is then reaped, its jobs queued
    /// again and a replacement started, as for any worker that dies); the jobs of one attached
    /// by hand go back to the queue, and whichever copy finishes first is recorded.
    fn stop_stalled(&mut self, children: &HashSet<u64>) {
        if !self.detect_stalls {
            return;
        }
        let busy: HashSet<u64> = self.in_flight.values().copied().collect();
        self.cpu_seen.retain(|w, _| busy.contains(w));
        let now = Instant::now();
        let mut hung: Vec<u64> = Vec::new();
        for &worker in &busy {
            let Some(ticks) = ipc::process_cpu_ticks(worker) else {
                continue;
            };
            let seen = self.cpu_seen.entry(worker).or_insert((ticks, now));
            if seen.0 != ticks {
                *seen = (ticks, now);
            } else if now - seen.1 > self.setup.opts.stall_timeout {
                hung.push(worker);
            }
        }
        hung.sort_unstable();
        for worker in hung {
            tracing::warn!(
                worker,
                seconds = self.setup.opts.stall_timeout.as_secs_f64(),
                "a worker with a job used no CPU for too long; it seems hung"
            );
            self.cpu_seen.remove(&worker);
            if children.contains(&worker) {
                // SAFETY: plain signal delivery to a child we started. SIGKILL, because a
                // stopped or hung process does not act on SIGTERM.
                unsafe {
                    libc::kill(worker as libc::pid_t, libc::SIGKILL);
                }
                continue;
            }
            self.requeue(worker);
        }
    }

    /// Puts the jobs out with `worker` back at the front of the queue, in plan order, so that
    /// they are the next ones handed out.
    pub(super) fn requeue(&mut self, worker: u64) {
        let mut jobs: Vec<JobKey> = (self.in_flight.iter())
            .filter(|&(_, &w)| w == worker)
            .map(|(k, _)| k.clone())
            .collect();
        jobs.sort();
        for key in jobs.into_iter().rev() {
            self.in_flight.remove(&key);
            tracing::warn!(%key, worker, "job queued again");
            self.setup.queue.push_front(key);
        }
    }

    /// Reaps exited workers and finds dead attached ones; their jobs go back to the queue, and
    /// replacements are started while work remains.
    pub(super) fn check_workers(&mut self) -> anyhow::Result<()> {
        let mut lost = Vec::new();
        let mut i = 0;
        while i < self.children.len() {
            if let Some(status) = self.children[i].child.try_wait()? {
                let pid = self.children[i].pid;
                self.children.remove(i);
                let had_jobs = self.in_flight.values().any(|&w| w == pid as u64);
                if !status.success() || had_jobs {
                    tracing::warn!(pid, %status, "a worker stopped unexpectedly");
                    lost.push(pid as u64);
                }
                continue;
            }
            i += 1;
        }
        // Workers attached by hand are no children of ours: they are alive while their
        // iceoryx2 node is (a process id can be reused, or belong to an unreaped zombie).
        let children: HashSet<u64> = self.children.iter().map(|c| c.pid as u64).collect();
        let attached_busy = (self.in_flight.values())
            .chain(self.held.iter().map(|(w, _)| w))
            .any(|w| !children.contains(w));
        let due = self
            .nodes_listed
            .is_none_or(|at| at.elapsed() >= LIST_NODES_EVERY);
        if attached_busy || due || children.is_empty() {
            self.live_workers = self.list_live_workers();
            self.nodes_listed = Some(Instant::now());
        }
        let alive = &self.live_workers;
        let attached_alive = alive.difference(&children).count();
        let mut attached: Vec<u64> = self
            .in_flight
            .values()
            .copied()
            .filter(|w| !children.contains(w) && !alive.contains(w))
            .collect();
        attached.sort_unstable();
        attached.dedup();
        lost.extend(attached);
        self.stop_stalled(&children);
        for pid in lost {
            self.requeue(pid);
        }
        let work_left = !self.setup.queue.is_empty();
        let limit = 3 * self.setup.opts.workers;
        let wanted = self
            .setup
            .opts
            .workers
            .min(self.setup.queue.len() + self.in_flight.len());
        while work_left && self.children.len() < wanted {
            if self.workers_replaced >= limit {
                bail!(
                    "workers keep stopping unexpectedly ({} replaced); giving up",
                    self.workers_replaced
                );
            }
            self.workers_replaced += 1;
            self.spawn()?;
        }
        self.workers_alive = self.children.len() + attached_alive;
        if work_left && self.children.is_empty() && attached_alive == 0 {
            bail!("no worker is left to run the remaining jobs");
        }
        Ok(())
    }

    /// Process ids of the workers whose node is alive (dead nodes are cleaned up on the way).
    fn list_live_workers(&self) -> HashSet<u64> {
        (self.scope.live_nodes().iter())
            .filter_map(|n| n.strip_prefix(worker::NODE_PREFIX)?.parse().ok())
            .collect()
    }
}
