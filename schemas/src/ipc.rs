//! Shared-memory messages of the sweep server (iceoryx2). Every type is `#[repr(C)]`, holds no
//! pointers, and carries a `type_name` so that separately built programs agree on it. Integers
//! are little-endian native; `f64` is IEEE 754 binary64.
//!
//! Services of one experiment (names relative to the experiment's iceoryx2 prefix):
//!
//! | service | pattern | payload |
//! |---|---|---|
//! | `irlab/work` | request-response | request `[EpisodeSums]` with header `WorkerReport`, response `Assignment` |
//! | `irlab/coordinator-wake` | event | workers notify after every request |
//! | `irlab/worker-wake` | event | the coordinator notifies after every response |
//! | `irlab/trainer/<checksum>` | publish-subscribe | `[f32]` trainer table with header `TrainerHeader` |

use iceoryx2::prelude::ZeroCopySend;

/// What a job asks a worker to do: runs `run_start..run_end` of one point of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("IrlabJobSpec")]
#[repr(C)]
pub struct JobSpec {
    /// Identifies the sweep plan; the coordinator ignores results that name another plan.
    pub plan_hash: u64,
    /// Point id (0-based, as in points.csv).
    pub point: u32,
    /// CRC-32 of the trainer table to use (irl with the built-in advisor), naming the service
    /// `irlab/trainer/<hex>`.
    pub trainer_checksum: u32,
    /// First run of the job (0-based).
    pub run_start: u64,
    /// One past the last run.
    pub run_end: u64,
    /// Environments the worker steps in lockstep.
    pub batch: u32,
    /// irl: 0 = the built-in trainer advises, 1 = advisors attached to the sweep.
    pub advisor: u32,
    /// irl with external advisors: how long a question waits, in milliseconds.
    pub advice_timeout_ms: u32,
    /// Length of `params` in bytes.
    pub params_len: u32,
    /// The point's experiment parameters, resolved: UTF-8 TOML, one `name = value` line per
    /// parameter that applies (names as in sweep files). The worker checks them as any other
    /// input.
    pub params: [u8; JOB_PARAMS_BYTES],
    /// A_s of the 45 acting states, bit a set iff action a is afforded (then 3 bytes padding).
    pub masks: [u8; 48],
}

/// Room for a job's parameters.
pub const JOB_PARAMS_BYTES: usize = 1024;

/// The coordinator's answer to a `WorkerReport`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("IrlabAssignment")]
#[repr(C)]
pub struct Assignment {
    /// `ASSIGN_JOB`: do `job`; `ASSIGN_STOP`: no more work, exit.
    pub kind: u32,
    pub _pad: u32,
    pub job: JobSpec,
}

pub const ASSIGN_JOB: u32 = 0;
pub const ASSIGN_STOP: u32 = 1;

/// Header of every request a worker sends.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("IrlabWorkerReport")]
#[repr(C)]
pub struct WorkerReport {
    /// The worker's process id.
    pub worker: u64,
    /// `REPORT_READY`: no result, give me work; `REPORT_DONE`: the payload holds the results of
    /// `job`; `REPORT_FAILED`: `job` could not be run, `message` says why.
    pub kind: u32,
    /// Length of `message` in bytes (UTF-8).
    pub message_len: u32,
    pub plan_hash: u64,
    pub point: u32,
    pub _pad: u32,
    pub run_start: u64,
    pub run_end: u64,
    /// Env-steps the job took.
    pub env_steps: u64,
    /// Seconds of engine time the job took.
    pub engine_seconds: f64,
    /// External advice: answers to questions already answered or past their deadline.
    pub late_or_duplicate: u64,
    /// External advice: latencies of answered questions, bucket `i` counting those of
    /// 2^(i/4) − 1 to 2^((i+1)/4) − 1 microseconds.
    pub latency: [u32; LATENCY_BUCKETS],
    pub message: [u8; 256],
}

/// Buckets of `WorkerReport::latency`.
pub const LATENCY_BUCKETS: usize = 128;

impl Default for WorkerReport {
    fn default() -> Self {
        WorkerReport {
            worker: 0,
            kind: REPORT_READY,
            message_len: 0,
            plan_hash: 0,
            point: 0,
            _pad: 0,
            run_start: 0,
            run_end: 0,
            env_steps: 0,
            engine_seconds: 0.0,
            late_or_duplicate: 0,
            latency: [0; LATENCY_BUCKETS],
            message: [0; 256],
        }
    }
}

pub const REPORT_READY: u32 = 0;
pub const REPORT_DONE: u32 = 1;
pub const REPORT_FAILED: u32 = 2;

impl WorkerReport {
    pub fn set_message(&mut self, text: &str) {
        let mut end = text.len().min(self.message.len());
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.message[..end].copy_from_slice(&text.as_bytes()[..end]);
        self.message_len = end as u32;
    }

    pub fn message(&self) -> String {
        let len = (self.message_len as usize).min(self.message.len());
        String::from_utf8_lossy(&self.message[..len]).into_owned()
    }
}

/// The per-episode sums, said once. `EpisodeSums` below (the worker's message and the journal
/// record) and irlab's `EpisodeTally` (the aggregate) are both made from this list:
/// `episode_sum_fields!(m)` calls `m! { … }` with one `name: aggregate type => wire type` per
/// field, so a field added here reaches all of them, and every conversion between them, at once.
/// Counts are `u64`, signed sums `i64`; sums of squares are `u128` in the aggregate and
/// `Wide` (two halves) on the wire.
#[macro_export]
macro_rules! episode_sum_fields {
    ($m:ident) => {
        $m! {
            /// Runs summed.
            runs: u64 => u64,
            successes: u64 => u64,
            failures: u64 => u64,
            truncations: u64 => u64,
            /// Σ actions.
            steps: u64 => u64,
            /// Σ actions².
            steps_sq: u128 => $crate::ipc::Wide,
            /// Σ actions over successful runs.
            success_steps: u64 => u64,
            /// Σ reward in hundredths.
            reward_centi: i64 => i64,
            /// Σ (reward in hundredths)².
            reward_centi_sq: u128 => $crate::ipc::Wide,
            /// Σ advised actions.
            advised: u64 => u64,
            /// Σ advice asked.
            asked: u64 => u64,
            /// Σ questions answered in time (with an action or with "no advice").
            answered: u64 => u64,
            /// Σ questions timed out.
            timed_out: u64 => u64,
            /// Σ answers rejected.
            rejected: u64 => u64,
            /// Σ advice given by the teaching strategy (followed or not).
            given: u64 => u64,
            /// Σ questions the student asked.
            asks: u64 => u64,
            /// Σ steps at which the teacher paid attention.
            attention: u64 => u64,
            /// Σ budget left at the episode's end, over the runs with a limited budget.
            budget_left: u64 => u64,
            /// Runs with a limited budget.
            budget_runs: u64 => u64,
            /// Runs whose budget ran out in this episode.
            budget_out: u64 => u64,
            /// Advise: Σ labels given, right, wrong.
            feedback_given: u64 => u64,
            feedback_right: u64 => u64,
            feedback_wrong: u64 => u64,
            /// Evaluation after this episode: runs evaluated, their episodes and outcomes.
            eval_runs: u64 => u64,
            eval_episodes: u64 => u64,
            eval_successes: u64 => u64,
            eval_failures: u64 => u64,
            eval_truncations: u64 => u64,
            /// Σ over runs of S_r, the actions of run r's evaluation episodes, and Σ S_r².
            eval_steps: u64 => u64,
            eval_steps_sq: u128 => $crate::ipc::Wide,
            /// Σ over runs of R_r, the reward in hundredths of run r's evaluation episodes,
            /// and Σ R_r².
            eval_reward_centi: i64 => i64,
            eval_reward_centi_sq: u128 => $crate::ipc::Wide,
            /// Runs whose last episode this is, and over them: Σ of each run's total reward
            /// (hundredths), Σ of its square, Σ of its total evaluation reward.
            run_ends: u64 => u64,
            run_reward_centi: i64 => i64,
            run_reward_centi_sq: u128 => $crate::ipc::Wide,
            run_eval_reward_centi: i64 => i64,
        }
    };
}

/// A 128-bit sum as two 64-bit halves, low first (a `u128` field would make the record 16-byte
/// aligned).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("IrlabWide")]
#[repr(C)]
pub struct Wide {
    pub lo: u64,
    pub hi: u64,
}

impl From<u128> for Wide {
    fn from(v: u128) -> Wide {
        Wide {
            lo: v as u64,
            hi: (v >> 64) as u64,
        }
    }
}

impl From<Wide> for u128 {
    fn from(w: Wide) -> u128 {
        (w.hi as u128) << 64 | w.lo as u128
    }
}

macro_rules! define_episode_sums {
    ($($(#[doc = $doc:literal])* $name:ident: $aggregate:ty => $wire:ty),* $(,)?) => {
        /// Exact integer sums over the runs of a job for one episode, in the order of
        /// `episode_sum_fields!`. The journal stores the same values.
        #[derive(
            Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, serde::Serialize,
            serde::Deserialize,
        )]
        #[type_name("IrlabEpisodeSums")]
        #[repr(C)]
        pub struct EpisodeSums {
            $($(#[doc = $doc])* pub $name: $wire,)*
        }
    };
}

episode_sum_fields!(define_episode_sums);

/// Header of the published trainer table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("IrlabTrainerHeader")]
#[repr(C)]
pub struct TrainerHeader {
    /// CRC-32 of the trainer file body.
    pub checksum: u32,
    /// Rows (46) and columns (8) of the row-major table.
    pub states: u32,
    pub actions: u32,
    /// Process id of the publisher.
    pub publisher: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_sums_keep_their_layout_of_eight_byte_words() {
        // Wide halves, not u128: the record stays 8-byte aligned with no padding.
        assert_eq!(std::mem::align_of::<EpisodeSums>(), 8);
        assert_eq!(std::mem::size_of::<EpisodeSums>() % 8, 0);
        let w = Wide::from((7u128 << 64) + 5);
        assert_eq!((w.lo, w.hi), (5, 7));
        assert_eq!(u128::from(w), (7u128 << 64) + 5);
    }
}
