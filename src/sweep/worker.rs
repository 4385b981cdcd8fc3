//! A sweep worker: asks the coordinator for a job, steps it with the batch engine, sends the
//! per-episode sums back in the next request, until told to stop. The trainer table of `irl`
//! jobs is read in place from the advisor service's shared memory.

use super::run_job;
use crate::ipc::{self, EVENT_REQUEST, Ipc, Scope};
use anyhow::{Context, anyhow, bail};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;
use irlab_schemas::ipc::{
    ASSIGN_JOB, ASSIGN_STOP, Assignment, EpisodeSums, JobSpec, REPORT_DONE, REPORT_FAILED,
    REPORT_READY, TrainerHeader, WorkerReport,
};
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// How often a waiting worker checks that its coordinator is still there.
const LIVENESS: Duration = Duration::from_millis(500);
/// How long a new worker waits for a coordinator to appear.
const FIND_COORDINATOR: Duration = Duration::from_secs(5);

/// Name prefix of worker nodes; the process id follows.
pub const NODE_PREFIX: &str = "irlab-worker-";

/// A trainer table held in place: the sample stays loaned for the worker's life.
struct Trainer {
    // Dropped before the subscriber it came from.
    sample: Sample<Ipc, [f32], TrainerHeader>,
    _subscriber: Subscriber<Ipc, [f32], TrainerHeader>,
}

/// Runs a worker for the sweep writing to `dir` until the sweep ends or a signal stops it.
pub fn run(dir: &Path) -> anyhow::Result<()> {
    let scope = match Scope::for_dir(dir) {
        Ok(scope) => scope,
        Err(_) => {
            return Err(crate::cli::input_error(format!(
                "--attach {}: no such directory (give the --out directory of a running sweep)",
                dir.display()
            )));
        }
    };
    let result = serve(dir, &scope);
    scope.tidy();
    result
}

fn serve(dir: &Path, scope: &Scope) -> anyhow::Result<()> {
    if !dir.is_dir() {
        return Err(crate::cli::input_error(format!(
            "--attach {}: no such directory (give the --out directory of a running sweep)",
            dir.display()
        )));
    }
    let pid = std::process::id();
    let node = scope.node(&format!("{NODE_PREFIX}{pid}"))?;
    let work = ipc::work_service(&node)?;
    let deadline = Instant::now() + FIND_COORDINATOR;
    let coordinator = loop {
        if work.dynamic_config().number_of_servers() > 0
            && let Some(id) = scope.live_node_id(ipc::COORDINATOR_NODE)
        {
            break id;
        }
        if Instant::now() > deadline {
            return Err(crate::cli::input_error(format!(
                "no sweep is running in {} (nothing serves its jobs)",
                dir.display()
            )));
        }
        if node.wait(Duration::from_millis(20)).is_err() {
            return Ok(());
        }
    };
    let client = work
        .client_builder()
        .initial_max_slice_len(1024)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| anyhow!("cannot connect to the job service: {e:?}"))?;
    let wake_coordinator = ipc::notifier(&ipc::wake_service(&node, "coordinator")?, EVENT_REQUEST)?;
    let wake_me = ipc::listener(&ipc::wake_service(&node, "worker")?)?;
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let _wake_guard = waitset
        .attach_notification(&wake_me)
        .map_err(|e| anyhow!("waitset: {e:?}"))?;

    let mut trainers: HashMap<u32, Trainer> = HashMap::new();
    let mut report = WorkerReport {
        worker: pid as u64,
        kind: REPORT_READY,
        ..WorkerReport::default()
    };
    let mut sums: Vec<EpisodeSums> = Vec::new();
    loop {
        let mut request = client
            .loan_slice_uninit(sums.len())
            .map_err(|e| anyhow!("cannot loan a request: {e:?}"))?;
        *request.user_header_mut() = report;
        let pending = request
            .write_from_slice(&sums)
            .send()
            .map_err(|e| anyhow!("cannot send a request: {e:?}"))?;
        wake_coordinator
            .notify()
            .map_err(|e| anyhow!("cannot notify the coordinator: {e:?}"))?;

        // Wait for the answer; check now and then that the coordinator is still there.
        let assignment: Assignment = loop {
            if let Some(response) = pending
                .receive()
                .map_err(|e| anyhow!("cannot receive a response: {e:?}"))?
            {
                break *response;
            }
            let result = waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, LIVENESS)
                .map_err(|e| anyhow!("waitset: {e:?}"))?;
            if matches!(
                result,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                return Ok(());
            }
            let _ = wake_me.try_wait(|_| {});
            // A coordinator killed outright cannot say goodbye: look for its node (and remove
            // what it left behind). A new coordinator resuming the sweep is not ours either.
            if scope.live_node_id(ipc::COORDINATOR_NODE) != Some(coordinator) {
                bail!("the coordinator of {} is gone", dir.display());
            }
        };
        if assignment.kind == ASSIGN_STOP {
            return Ok(());
        }
        if assignment.kind != ASSIGN_JOB {
            bail!("unknown assignment kind {}", assignment.kind);
        }
        let job = assignment.job;
        report = WorkerReport {
            worker: pid as u64,
            plan_hash: job.plan_hash,
            point: job.point,
            run_start: job.run_start,
            run_end: job.run_end,
            ..WorkerReport::default()
        };
        let start = Instant::now();
        let outcome = trainer_for(&node, &mut trainers, &job)
            .and_then(|q| run_job(&job, q, &|| node.wait(Duration::ZERO).is_ok()));
        match outcome {
            Ok(Some(tallies)) => {
                report.kind = REPORT_DONE;
                report.env_steps = tallies.episodes.iter().map(|t| t.steps).sum();
                report.engine_seconds = start.elapsed().as_secs_f64();
                sums = tallies.episodes.iter().map(super::sums_of).collect();
            }
            Ok(None) => return Ok(()), // stopped by a signal; the job is redone elsewhere
            Err(message) => {
                report.kind = REPORT_FAILED;
                report.set_message(&message);
                sums.clear();
            }
        }
    }
}

/// The trainer table a job needs, read in place from shared memory.
fn trainer_for<'t>(
    node: &Node<Ipc>,
    trainers: &'t mut HashMap<u32, Trainer>,
    job: &JobSpec,
) -> Result<Option<&'t [f32]>, String> {
    if job.method != super::method_code(crate::engine::Method::Irl) {
        return Ok(None);
    }
    let checksum = job.trainer_checksum;
    let trainer = match trainers.entry(checksum) {
        std::collections::hash_map::Entry::Occupied(held) => held.into_mut(),
        std::collections::hash_map::Entry::Vacant(slot) => {
            slot.insert(subscribe_trainer(node, checksum).map_err(|e| format!("{e:#}"))?)
        }
    };
    Ok(Some(trainer.sample.payload()))
}

fn subscribe_trainer(node: &Node<Ipc>, checksum: u32) -> anyhow::Result<Trainer> {
    let service = ipc::trainer_service(node, checksum)?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("cannot subscribe to the trainer table: {e:?}"))?;
    let deadline = Instant::now() + FIND_COORDINATOR;
    loop {
        if let Some(sample) = subscriber
            .receive()
            .map_err(|e| anyhow!("cannot receive the trainer table: {e:?}"))?
        {
            let header = *sample.user_header();
            let expected = crate::task::REGULAR_STATES * crate::task::ACTIONS;
            if header.checksum != checksum || sample.payload().len() != expected {
                bail!(
                    "the trainer table published as {checksum:08x} is {} values with checksum {:08x}",
                    sample.payload().len(),
                    header.checksum
                );
            }
            return Ok(Trainer {
                sample,
                _subscriber: subscriber,
            });
        }
        if Instant::now() > deadline {
            bail!("no advisor publishes the trainer table {checksum:08x}");
        }
        node.wait(Duration::from_millis(10))
            .context("interrupted while waiting for the trainer table")?;
    }
}
