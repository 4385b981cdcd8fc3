//! A sweep worker: asks the coordinator for a job, steps it with the batch engine, sends the
//! per-episode sums back in the next request, until told to stop. The trainer table of `irl`
//! jobs is read in place from the advisor service's shared memory.

use super::run_job;
use crate::advice::AdviceClient;
use crate::engine::external::AdviceChannel;
use crate::ipc::{self, EVENT_REQUEST, Ipc, Scope};
use crate::results::Tallies;
use anyhow::{anyhow, bail};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;
use irlab_schemas::ipc::{
    ASSIGN_JOB, ASSIGN_STOP, Assignment, EpisodeSums, JobSpec, REPORT_DONE, REPORT_FAILED,
    REPORT_READY, TrainerHeader, WorkerReport,
};
use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::time::{Duration, Instant};

/// Requests a worker keeps out at once: while it steps one job, the answer with the next one is
/// already on its way, so the round trip to the coordinator costs no engine time.
const IN_FLIGHT: usize = 2;

/// How often a waiting worker checks that its coordinator is still there.
const LIVENESS: Duration = Duration::from_millis(500);
/// How long a worker waits for the trainer table of its job to be published.
const FIND_TRAINER: Duration = Duration::from_secs(5);

/// Name prefix of worker nodes; the process id follows.
pub const NODE_PREFIX: &str = "irlab-worker-";

/// A trainer table held in place: the sample stays loaned for the worker's life.
struct Trainer {
    // Dropped before the subscriber it came from.
    sample: Sample<Ipc, [f32], TrainerHeader>,
    _subscriber: Subscriber<Ipc, [f32], TrainerHeader>,
}

/// Runs a worker for the sweep writing to `dir` until the sweep ends or a signal stops it.
/// With no sweep serving jobs there yet, it says so and waits for one, at most `timeout`.
pub fn run(dir: &Path, timeout: Option<Duration>) -> anyhow::Result<()> {
    if !dir.is_dir() {
        return Err(crate::error::input_error(format!(
            "--attach {}: no such directory (give the --out directory of a running sweep)",
            dir.display()
        )));
    }
    if finished(dir) && !coordinator_alive(dir) {
        eprintln!(
            "worker: the sweep in {} has finished; nothing to do",
            dir.display()
        );
        return Ok(());
    }
    // Tidied on every way out; made before the node so that it outlives it.
    let scope = Scope::enter(dir)?;
    serve(dir, &scope, timeout)
}

/// Whether the sweep in `dir` finished: its manifest is written last, once every job is in.
fn finished(dir: &Path) -> bool {
    dir.join(super::coordinator::MANIFEST).exists()
}

fn coordinator_alive(dir: &Path) -> bool {
    Scope::for_dir(dir).is_ok_and(|s| s.live_node_id(ipc::COORDINATOR_NODE).is_some())
}

fn serve(dir: &Path, scope: &Scope, timeout: Option<Duration>) -> anyhow::Result<()> {
    let pid = std::process::id();
    let node = scope.node(&format!("{NODE_PREFIX}{pid}"))?;
    let work = ipc::work_service(&node)?;
    let start = Instant::now();
    let mut told = false;
    let coordinator = loop {
        if work.dynamic_config().number_of_servers() > 0
            && let Some(id) = scope.live_node_id(ipc::COORDINATOR_NODE)
        {
            break id;
        }
        if finished(dir) {
            eprintln!(
                "worker: the sweep in {} has finished; nothing to do",
                dir.display()
            );
            return Ok(());
        }
        if let Some(limit) = timeout
            && start.elapsed() > limit
        {
            return Err(crate::error::input_error(format!(
                "no sweep served jobs in {} within --timeout {} s",
                dir.display(),
                limit.as_secs_f64()
            )));
        }
        if !told && start.elapsed() > Duration::from_millis(200) {
            let limit = timeout.map_or(String::new(), |t| {
                format!(", at most {} s", t.as_secs_f64())
            });
            eprintln!(
                "worker: waiting for a sweep to serve jobs in {} (start `irlab sweep FILE --out {}`; Ctrl-C to stop{limit})",
                dir.display(),
                dir.display()
            );
            told = true;
        }
        if !ipc::wait(&node, Duration::from_millis(20)) {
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

    // The sums are written straight into the loaned request: no copy of them is made (and
    // no buffer of a few hundred kilobytes allocated, faulted in and freed per job).
    let send = |report: &WorkerReport, tallies: Option<&Tallies>| -> anyhow::Result<Pending> {
        let len = tallies.map_or(0, |t| t.episodes().len());
        let request = client
            .loan_slice_uninit(len)
            .map_err(|e| anyhow!("cannot loan a request: {e:?}"))?;
        let mut sums = tallies.into_iter().flat_map(|t| t.episodes());
        let mut request = request.write_from_fn(|_| {
            sums.next()
                .expect("as many tallies as the request holds")
                .to_sums()
        });
        *request.user_header_mut() = *report;
        let pending = request
            .send()
            .map_err(|e| anyhow!("cannot send a request: {e:?}"))?;
        wake_coordinator
            .notify()
            .map_err(|e| anyhow!("cannot notify the coordinator: {e:?}"))?;
        Ok(pending)
    };

    let ready = WorkerReport {
        worker: pid as u64,
        kind: REPORT_READY,
        ..WorkerReport::default()
    };
    let mut trainers: HashMap<u32, Trainer> = HashMap::new();
    let mut advice: Option<AdviceClient> = None;
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut jobs: VecDeque<JobSpec> = VecDeque::new();
    let mut stop = false;
    for _ in 0..IN_FLIGHT {
        pending.push_back(send(&ready, None)?);
    }
    loop {
        // Take in every answer that has arrived; each request gets exactly one.
        let mut waiting = VecDeque::with_capacity(pending.len());
        for p in pending.drain(..) {
            match p
                .receive()
                .map_err(|e| anyhow!("cannot receive a response: {e:?}"))?
            {
                Some(answer) if answer.kind == ASSIGN_JOB => jobs.push_back(answer.job),
                Some(answer) if answer.kind == ASSIGN_STOP => stop = true,
                Some(answer) => bail!("unknown assignment kind {}", answer.kind),
                None => waiting.push_back(p),
            }
        }
        pending = waiting;

        if let Some(job) = jobs.pop_front() {
            if job.advisor == 1 && advice.is_none() {
                advice = Some(AdviceClient::new(&node, scope, job.batch as usize, false)?);
            }
            let channel = advice.as_mut().map(|c| c as &mut dyn AdviceChannel);
            let Some((report, tallies)) = run_one(&node, &mut trainers, channel, &job, pid) else {
                return Ok(()); // stopped by a signal; the job is redone elsewhere
            };
            // The results ask for the next job; the answer arrives while the next one runs.
            pending.push_back(send(&report, tallies.as_ref())?);
            continue;
        }
        if stop || pending.is_empty() {
            return Ok(());
        }
        if ipc::stop_requested() {
            return Ok(());
        }
        let result = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, LIVENESS)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        if matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            ipc::request_stop();
            return Ok(());
        }
        let _ = wake_me.try_wait(|_| {});
        // A coordinator killed outright cannot say goodbye: look for its node (and remove what
        // it left behind). A new coordinator resuming the sweep is not ours either.
        if scope.live_node_id(ipc::COORDINATOR_NODE) != Some(coordinator) {
            if finished(dir) {
                eprintln!("worker: the sweep in {} has finished", dir.display());
                return Ok(());
            }
            bail!("the coordinator of {} is gone", dir.display());
        }
    }
}

type Pending = PendingResponse<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;

/// Runs one job: the report and the tallies to send back (none if it failed), or `None` if a
/// signal stopped it.
fn run_one(
    node: &Node<Ipc>,
    trainers: &mut HashMap<u32, Trainer>,
    channel: Option<&mut dyn AdviceChannel>,
    job: &JobSpec,
    pid: u32,
) -> Option<(WorkerReport, Option<Tallies>)> {
    let mut report = WorkerReport {
        worker: pid as u64,
        plan_hash: job.plan_hash,
        point: job.point,
        run_start: job.run_start,
        run_end: job.run_end,
        ..WorkerReport::default()
    };
    let start = Instant::now();
    let external = job.advisor == 1;
    let channel = channel.filter(|_| external);
    let builtin_advice = super::spec_of_job(job)
        .map(|(spec, _)| spec.method == crate::engine::Method::Irl && !external);
    let outcome = if external {
        run_job(job, None, channel, &|| ipc::wait(node, Duration::ZERO))
    } else {
        builtin_advice
            .and_then(|needed| trainer_for(node, trainers, job, needed))
            .and_then(|q| run_job(job, q, None, &|| ipc::wait(node, Duration::ZERO)))
    };
    match outcome {
        Ok(Some((tallies, traffic))) => {
            report.kind = REPORT_DONE;
            report.env_steps = tallies.steps();
            report.engine_seconds = start.elapsed().as_secs_f64();
            report.late_or_duplicate = traffic.late_or_duplicate;
            for (out, &n) in report.latency.iter_mut().zip(&traffic.latencies.buckets) {
                *out = n.min(u32::MAX as u64) as u32;
            }
            Some((report, Some(tallies)))
        }
        Ok(None) => None,
        Err(message) => {
            report.kind = REPORT_FAILED;
            report.set_message(&message);
            Some((report, None))
        }
    }
}

/// The trainer table a job needs, read in place from shared memory.
fn trainer_for<'t>(
    node: &Node<Ipc>,
    trainers: &'t mut HashMap<u32, Trainer>,
    job: &JobSpec,
    needed: bool,
) -> Result<Option<&'t [f32]>, String> {
    if !needed {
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
    // The table reaches a new subscriber when its publisher next looks for one: wake the
    // coordinator so that it does (a standalone `irlab advisor` looks every 100 ms).
    let _ = ipc::notifier(&ipc::wake_service(node, "coordinator")?, EVENT_REQUEST)?.notify();
    let deadline = Instant::now() + FIND_TRAINER;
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
            // Data from another process, checked as a trainer file is on load.
            if let Some(i) = sample.payload().iter().position(|v| !v.is_finite()) {
                bail!(
                    "the trainer table published as {checksum:08x} holds a non-finite value ({} at state {}, action {})",
                    sample.payload()[i],
                    i / crate::task::ACTIONS,
                    i % crate::task::ACTIONS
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
        if !ipc::wait(node, Duration::from_millis(10)) {
            bail!("interrupted while waiting for the trainer table");
        }
    }
}
