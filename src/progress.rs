//! Progress on stderr while an experiment runs: a bar with the rate and the time left on a
//! terminal, log lines otherwise. The time left is only shown once some work has finished in
//! this process (before that there is nothing to extrapolate from).

use crate::engine::{EpisodeRecord, PlainEpisode, Sink};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How often log lines are written when stderr is no terminal.
const LOG_EVERY: Duration = Duration::from_secs(2);

/// Progress of `total` units of work (runs, episodes), `done` of them finished before.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    unit: &'static str,
    start: Instant,
    first: u64,
    last_log: Instant,
    total: u64,
}

impl Progress {
    pub fn new(total: u64, done: u64, unit: &'static str) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}")
                    .expect("valid template"),
            );
            bar.set_position(done);
            bar
        });
        Progress {
            bar,
            unit,
            start: Instant::now(),
            first: done,
            last_log: Instant::now(),
            total,
        }
    }

    /// Whether a bar is shown (stderr is a terminal).
    pub fn on_terminal(&self) -> bool {
        self.bar.is_some()
    }

    /// The time left, from the rate of the work finished in this process; `None` before any.
    pub fn eta(&self, done: u64) -> Option<Duration> {
        let new = done.checked_sub(self.first).filter(|&n| n > 0)?;
        let secs = self.start.elapsed().as_secs_f64() / new as f64 * (self.total - done) as f64;
        Some(Duration::from_secs_f64(secs.min(1e12)))
    }

    /// Shows `done` units finished, `steps` env-steps taken in this process, and `detail`.
    pub fn show(&mut self, done: u64, steps: u64, detail: &str) {
        let done = done.min(self.total);
        let rate = steps as f64 / self.start.elapsed().as_secs_f64().max(1e-9) / 1e6;
        let eta = self.eta(done);
        if let Some(bar) = &self.bar {
            bar.set_position(done);
            let eta = eta.map_or(String::new(), |d| format!("  ETA {}", duration(d)));
            bar.set_message(format!(
                "{}  {rate:.1} M env-steps/s{detail}{eta}",
                self.unit
            ));
        } else if self.last_log.elapsed() >= LOG_EVERY {
            self.last_log = Instant::now();
            let done = format!("{done}/{}", self.total);
            let rate = format!("{rate:.1}");
            match eta {
                Some(eta) => tracing::info!(
                    unit = self.unit,
                    done,
                    msteps_per_s = rate,
                    eta_s = format!("{:.0}", eta.as_secs_f64()),
                    "progress"
                ),
                None => tracing::info!(unit = self.unit, done, msteps_per_s = rate, "progress"),
            }
        }
    }

    pub fn done(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// A duration for people: `2h 05m`, `3m 20s`, `12s`.
pub fn duration(d: Duration) -> String {
    let s = d.as_secs();
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m {:02}s", s / 60, s % 60),
        3600..86_400 => format!("{}h {:02}m", s / 3600, s % 3600 / 60),
        _ => format!("{}d {:02}h", s / 86_400, s % 86_400 / 3600),
    }
}

/// Episodes and env-steps finished so far by every thread of a command.
#[derive(Debug, Default)]
pub struct Counter {
    episodes: AtomicU64,
    steps: AtomicU64,
}

impl Counter {
    pub fn episodes(&self) -> u64 {
        self.episodes.load(Ordering::Relaxed)
    }

    pub fn steps(&self) -> u64 {
        self.steps.load(Ordering::Relaxed)
    }
}

/// A sink that counts what passes through it into a shared `Counter`, every so often (not per
/// episode, so that threads do not contend for it).
pub struct Counting<'c, S> {
    pub inner: S,
    counter: &'c Counter,
    episodes: u64,
    steps: u64,
}

impl<'c, S> Counting<'c, S> {
    pub fn new(inner: S, counter: &'c Counter) -> Self {
        Counting {
            inner,
            counter,
            episodes: 0,
            steps: 0,
        }
    }

    /// Counts an episode of `steps` actions, published every 256 episodes.
    fn count(&mut self, steps: u32) {
        self.episodes += 1;
        self.steps += steps as u64;
        if self.episodes >= 256 {
            self.publish();
        }
    }

    fn publish(&mut self) {
        self.counter
            .episodes
            .fetch_add(std::mem::take(&mut self.episodes), Ordering::Relaxed);
        self.counter
            .steps
            .fetch_add(std::mem::take(&mut self.steps), Ordering::Relaxed);
    }
}

impl<S: Sink> Sink for Counting<'_, S> {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord) {
        self.inner.episode(run, episode, record);
        self.count(record.steps);
    }

    fn plain_episode(&mut self, run: u64, episode: u32, plain: PlainEpisode) {
        self.inner.plain_episode(run, episode, plain);
        self.count(plain.steps);
    }

    fn run_finished(&mut self, run: u64, q: &[f32]) {
        self.inner.run_finished(run, q);
        self.publish();
    }

    fn wants_tables(&self) -> bool {
        self.inner.wants_tables()
    }
}

/// Runs `work`, showing the progress of `total` episodes that it counts in `counter` as a bar
/// when stderr is a terminal (from a thread of its own, woken five times a second).
pub fn show_while<R: Send>(total: u64, counter: &Counter, work: impl FnOnce() -> R + Send) -> R {
    let mut progress = Progress::new(total, 0, "episodes");
    if !progress.on_terminal() {
        return work();
    }
    let finished = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            while !finished.load(Ordering::Relaxed) {
                progress.show(counter.episodes(), counter.steps(), "");
                std::thread::sleep(Duration::from_millis(200));
            }
            progress.done();
        });
        let result = work();
        finished.store(true, Ordering::Relaxed);
        result
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_time_left_is_guessed_before_work_finishes() {
        let p = Progress::new(100, 40, "runs");
        assert_eq!(p.eta(40), None);
        assert!(p.eta(41).is_some());
        assert_eq!(duration(Duration::from_secs(200)), "3m 20s");
        assert_eq!(duration(Duration::from_secs(7500)), "2h 05m");
    }
}
