//! The serving coordinator: its iceoryx2 ports, the loop that answers workers' requests, and
//! how completed jobs are recorded (journaled, then aggregated). It sleeps on a WaitSet between
//! events, so the cores stay with the workers. Looking after the workers (starting, replacing,
//! stopping them) is in `workers`.

use super::aggregate::Results;
use super::coordinator::{SweepOptions, WorkerRecord};
use super::inputs::Inputs;
use super::journal::Journal;
use super::plan::SweepPlan;
use super::workers::Spawned;
use super::{JobKey, job_spec};
use crate::advisor::{Publication, TrainerPublisher};
use crate::engine::external::AdviceTraffic;
use crate::error::{Interrupted, input_error};
use crate::ipc::{self, EVENT_RESPONSE, Entered, Ipc};
use crate::progress::Progress;
use crate::results::SweepEpisodes;
use anyhow::{Context, anyhow, bail};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use irlab_schemas::files::JournalEntryRef;
use irlab_schemas::ipc::{
    ASSIGN_JOB, ASSIGN_STOP, Assignment, EpisodeSums, REPORT_DONE, REPORT_FAILED, REPORT_READY,
    WorkerReport,
};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::time::{Duration, Instant};

/// How often the coordinator wakes without an event to check on its workers.
const TICK: Duration = Duration::from_millis(100);
/// How often the journal is flushed to disk while jobs complete (see `Journal::sync_every`).
const SYNC_EVERY: Duration = Duration::from_millis(200);
/// How long finished or interrupted workers get to exit before they are killed.
pub(super) const GRACE: Duration = Duration::from_secs(5);

/// What the serving coordinator starts from.
pub(super) struct ServerSetup<'a> {
    pub opts: &'a SweepOptions,
    pub plan: &'a SweepPlan,
    pub plan_hash: u64,
    pub inputs: &'a Inputs,
    pub queue: VecDeque<JobKey>,
    pub results: Results,
    pub journal: Journal,
    /// `episodes.csv`, written as points complete (a whole sweep's, not a shard's).
    pub episodes: Option<SweepEpisodes>,
    /// How to finish what an interruption leaves.
    pub resume_hint: &'static str,
}

pub(super) type Request = ActiveRequest<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;

/// Why serving stopped.
pub(super) enum Ending {
    Complete,
    Interrupted,
    Failed(anyhow::Error),
}

type JobServer = iceoryx2::port::server::Server<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;

/// The serving coordinator: its shared-memory ports, the jobs out, and the workers it started.
pub(super) struct Coordinator<'a> {
    pub(super) setup: ServerSetup<'a>,
    pub(super) node: Node<Ipc>,
    server: JobServer,
    wake_workers: Notifier<Ipc>,
    /// Taken by `serve` for its WaitSet; put back afterwards.
    wake_me: Option<iceoryx2::port::listener::Listener<Ipc>>,
    pub(super) publishers: Vec<TrainerPublisher>,
    /// Trainer tables a standalone advisor publishes: published here once it is gone.
    pub(super) published_elsewhere: Vec<&'a crate::trainer::Trainer>,
    trainer_of_point: Vec<u32>,
    masks_of_point: Vec<crate::affordances::Affordances>,
    pub(super) in_flight: HashMap<JobKey, u64>,
    /// Per worker with jobs out: its CPU ticks when last seen, and since when they have not
    /// moved.
    pub(super) cpu_seen: HashMap<u64, (u64, Instant)>,
    /// Whether a hung worker can be told from one that waits for an external advisor.
    pub(super) detect_stalls: bool,
    pub(super) held: Vec<(u64, Request)>,
    pub(super) children: Vec<Spawned>,
    /// Workers seen alive at the last look (started and attached).
    pub(super) workers_alive: usize,
    /// The workers whose node was alive when the scope's nodes were last listed, and when.
    pub(super) live_workers: HashSet<u64>,
    pub(super) nodes_listed: Option<Instant>,
    pub workers_started: usize,
    pub workers_replaced: usize,
    /// Jobs and env-steps per worker process, by pid.
    pub(super) work_done: BTreeMap<u64, WorkerRecord>,
    /// External advice of the jobs this coordinator recorded.
    pub traffic: AdviceTraffic,
    progress: Progress,
    /// Env-steps recorded before serving began (from the journal), for the rate.
    steps_before: u64,
    /// Last, so that it is tidied after every port and the node are gone.
    pub(super) scope: Entered,
}

fn uses_external_advisors(plan: &SweepPlan) -> bool {
    plan.points
        .iter()
        .any(|p| matches!(p.advisor, Some(super::plan::Advisor::External { .. })))
}

impl<'a> Coordinator<'a> {
    pub(super) fn start(setup: ServerSetup<'a>, scope: Entered) -> anyhow::Result<Coordinator<'a>> {
        let detect_stalls = !uses_external_advisors(setup.plan);
        let cleaned = scope.clean_dead_nodes();
        if !cleaned.is_empty() {
            tracing::info!(nodes = ?cleaned, "removed what crashed processes of this sweep left in shared memory");
        }
        let node = scope.node(ipc::COORDINATOR_NODE)?;
        let work = ipc::work_service(&node)?;
        if work.dynamic_config().number_of_servers() > 0 {
            return Err(input_error(format!(
                "another coordinator serves the sweep in {}",
                scope.dir.display()
            )));
        }
        let server: JobServer = work
            .server_builder()
            .create()
            .map_err(|e| anyhow!("cannot serve jobs: {e:?}"))?;
        let wake_workers = ipc::notifier(&ipc::wake_service(&node, "worker")?, EVENT_RESPONSE)?;
        let wake_me = ipc::listener(&ipc::wake_service(&node, "coordinator")?)?;

        let mut publishers = Vec::new();
        let mut published_elsewhere = Vec::new();
        for trainer in setup.inputs.trainers.values() {
            match TrainerPublisher::publish(&node, &trainer.trainer)? {
                Publication::Own(p) => publishers.push(p),
                Publication::Elsewhere => {
                    tracing::info!(
                        checksum = format!("{:08x}", trainer.trainer.checksum()),
                        "the trainer table is published by an advisor process"
                    );
                    published_elsewhere.push(&trainer.trainer);
                }
            }
        }
        let trainer_of_point = (setup.plan.points.iter())
            .map(|p| {
                setup
                    .inputs
                    .trainer_of(p)
                    .map_or(0, |t| t.trainer.checksum())
            })
            .collect();
        let masks_of_point = (setup.plan.points.iter())
            .map(|p| setup.inputs.of_point(p).affordances)
            .collect();
        let progress = Progress::new(setup.results.runs_wanted, setup.results.runs_done, "runs");
        let steps_before = setup.results.steps_done;
        let mut server = Coordinator {
            setup,
            scope,
            node,
            published_elsewhere,
            steps_before,
            server,
            wake_workers,
            wake_me: Some(wake_me),
            publishers,
            trainer_of_point,
            masks_of_point,
            in_flight: HashMap::new(),
            cpu_seen: HashMap::new(),
            detect_stalls,
            held: Vec::new(),
            children: Vec::new(),
            workers_alive: 0,
            live_workers: HashSet::new(),
            nodes_listed: None,
            workers_started: 0,
            workers_replaced: 0,
            work_done: BTreeMap::new(),
            traffic: AdviceTraffic::default(),
            progress,
        };
        let wanted = server.setup.opts.workers.min(server.setup.queue.len());
        for _ in 0..wanted {
            server.spawn()?;
        }
        server.workers_alive = server.children.len();
        Ok(server)
    }

    /// Serves until every job is done, a signal arrives or something fails.
    pub(super) fn serve(&mut self) -> Ending {
        let wake_me = self.wake_me.take().expect("served once");
        let ending = match self.serve_with(&wake_me) {
            Ok(ending) => ending,
            Err(e) => Ending::Failed(e),
        };
        self.wake_me = Some(wake_me);
        ending
    }

    fn serve_with(
        &mut self,
        wake_me: &iceoryx2::port::listener::Listener<Ipc>,
    ) -> anyhow::Result<Ending> {
        let waitset = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        let _wake = waitset
            .attach_notification(wake_me)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        let tick = waitset
            .attach_interval(TICK)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        loop {
            if ipc::stop_requested() {
                return Ok(Ending::Interrupted);
            }
            let mut ticked = false;
            let result = waitset
                .wait_and_process_once(|id| {
                    ticked |= id.has_event_from(&tick);
                    CallbackProgression::Continue
                })
                .map_err(|e| anyhow!("waitset: {e:?}"))?;
            if matches!(
                result,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                ipc::request_stop();
                return Ok(Ending::Interrupted);
            }
            let _ = wake_me.try_wait(|_| {});
            // A worker that subscribed to a trainer table wakes us: deliver it at once.
            for p in &self.publishers {
                p.update_connections();
            }
            self.serve_requests()?;
            if self.setup.queue.is_empty() && self.in_flight.is_empty() {
                return Ok(Ending::Complete);
            }
            // Requests are answered at once; looking after workers (listing nodes, reaping
            // processes) waits for the tick so that it never delays an answer.
            if ticked {
                self.setup
                    .journal
                    .sync_every(SYNC_EVERY)
                    .context("syncing the journal")?;
                self.check_workers()?;
                self.publish_abandoned_trainers()?;
                self.progress.show(
                    self.setup.results.runs_done,
                    self.setup.results.steps_done - self.steps_before,
                    &format!(", {} jobs running", self.in_flight.len()),
                );
            }
        }
    }

    fn serve_requests(&mut self) -> anyhow::Result<()> {
        while let Some(request) = self
            .server
            .receive()
            .map_err(|e| anyhow!("cannot receive a request: {e:?}"))?
        {
            let report = *request.user_header();
            match report.kind {
                REPORT_READY | REPORT_DONE => {}
                REPORT_FAILED => bail!(
                    "worker {} could not run point {} runs {}..{}: {}",
                    report.worker,
                    report.point,
                    report.run_start,
                    report.run_end,
                    report.message()
                ),
                other => bail!(
                    "worker {} sent an unknown report kind {other}",
                    report.worker
                ),
            }
            // Answer first, so the worker has its next job while the results are recorded.
            let finished = (report.kind == REPORT_DONE).then_some(JobKey {
                point: report.point,
                runs: report.run_start..report.run_end,
            });
            let answer = self.next_assignment(report.worker, finished.as_ref());
            if let Some(answer) = answer {
                respond(&request, answer)?;
                let _ = self.wake_workers.notify();
            }
            if report.kind == REPORT_DONE {
                self.complete(&report, request.payload())?;
            }
            if answer.is_none() {
                self.held.push((report.worker, request));
            }
        }
        // Requests held for work that might come back, or held back from a worker that has a
        // job to run still: answer those that can be now.
        let mut i = 0;
        while i < self.held.len() && !self.setup.queue.is_empty() {
            let worker = self.held[i].0;
            match self.next_assignment(worker, None) {
                Some(answer) => {
                    let (_, request) = self.held.remove(i);
                    respond(&request, answer)?;
                    let _ = self.wake_workers.notify();
                }
                None => i += 1,
            }
        }
        self.held.retain(|(_, r)| r.is_connected());
        // After the answers, so that the disk never keeps a worker waiting.
        self.setup
            .journal
            .sync_every(SYNC_EVERY)
            .context("syncing the journal")
    }

    /// Records a completed job (in the journal, not yet synced), or ignores results it has or
    /// did not ask for.
    fn complete(&mut self, report: &WorkerReport, sums: &[EpisodeSums]) -> anyhow::Result<()> {
        let key = JobKey {
            point: report.point,
            runs: report.run_start..report.run_end,
        };
        if report.plan_hash != self.setup.plan_hash {
            tracing::warn!(
                worker = report.worker,
                "ignoring results of another sweep plan"
            );
            return Ok(());
        }
        if self.setup.results.done_keys.contains(&key) {
            tracing::debug!(%key, "ignoring results of a job already recorded");
            self.in_flight.remove(&key);
            return Ok(());
        }
        if self.in_flight.remove(&key).is_none() {
            // Results from a worker of an earlier coordinator of this sweep: welcome if they are
            // exactly a job still waiting in the queue.
            let Some(pos) = self.setup.queue.iter().position(|k| *k == key) else {
                tracing::warn!(%key, "ignoring results that match no open job");
                return Ok(());
            };
            self.setup.queue.remove(pos);
        }
        let entry = JournalEntryRef {
            point: report.point,
            run_start: report.run_start,
            run_end: report.run_end,
            env_steps: report.env_steps,
            engine_seconds: report.engine_seconds,
            episodes: sums,
        };
        self.setup
            .results
            .add(&entry)
            .map_err(|why| anyhow!("worker {}: {why}", report.worker))?;
        let results = &mut self.setup.results;
        if let Some(episodes) = &self.setup.episodes
            && results.point_complete(report.point)
        {
            episodes.complete(report.point, results.release(report.point));
        }
        self.setup
            .journal
            .write(&entry)
            .context("journaling a completed job")?;
        let record = self
            .work_done
            .entry(report.worker)
            .or_insert_with(|| WorkerRecord {
                pid: report.worker,
                ..WorkerRecord::default()
            });
        record.jobs += 1;
        record.env_steps += report.env_steps;
        for (bucket, &n) in self
            .traffic
            .latencies
            .buckets
            .iter_mut()
            .zip(&report.latency)
        {
            *bucket += n as u64;
        }
        self.traffic.late_or_duplicate += report.late_or_duplicate;
        Ok(())
    }

    pub(super) fn worker_records(&self) -> Vec<WorkerRecord> {
        self.work_done.values().cloned().collect()
    }

    /// The answer for a worker asking for work (`finished`: the job its request reports done):
    /// its next job, `None` to hold the request, or stop.
    ///
    /// Workers keep a second request out so that their next job is at hand when one ends. Near
    /// the end that would leave a job waiting behind a running one while another worker sits
    /// idle: so a worker that still has a job to run gets another only while there are at least
    /// as many jobs queued as workers; otherwise its request is held until its job is done. A
    /// request is also held while the queue is empty but jobs are out (one may come back).
    fn next_assignment(&mut self, worker: u64, finished: Option<&JobKey>) -> Option<Assignment> {
        if self.setup.queue.is_empty() {
            return if self.in_flight.is_empty() {
                Some(stop_assignment())
            } else {
                None
            };
        }
        let holds = (self.in_flight.iter())
            .filter(|&(k, &w)| w == worker && Some(k) != finished)
            .count();
        if holds > 0 && self.setup.queue.len() < self.workers_alive.max(1) {
            return None;
        }
        let key = self.setup.queue.pop_front()?;
        let point = &self.setup.plan.points[key.point as usize];
        let job = job_spec(
            self.setup.plan_hash,
            &key,
            point,
            &self.masks_of_point[key.point as usize],
            self.trainer_of_point[key.point as usize],
            self.setup.opts.batch,
        );
        self.in_flight.insert(key, worker);
        Some(Assignment {
            kind: ASSIGN_JOB,
            _pad: 0,
            job,
        })
    }

    /// Publishes the trainer tables whose standalone advisor has gone (the coordinator holds
    /// every trainer of the plan), so that replacement workers still find them.
    fn publish_abandoned_trainers(&mut self) -> anyhow::Result<()> {
        let mut i = 0;
        while i < self.published_elsewhere.len() {
            let trainer = self.published_elsewhere[i];
            match TrainerPublisher::publish(&self.node, trainer)? {
                Publication::Own(p) => {
                    tracing::info!(
                        checksum = format!("{:08x}", trainer.checksum()),
                        "the advisor that published the trainer table is gone; the coordinator publishes it now"
                    );
                    self.publishers.push(p);
                    self.published_elsewhere.swap_remove(i);
                }
                Publication::Elsewhere => i += 1,
            }
        }
        Ok(())
    }

    /// Stops the workers; once they are told to and the journal is synced, a complete sweep's
    /// results go to `write` while they exit. Returns what `write` returns, or the error that
    /// ended the sweep.
    pub(super) fn finish<T>(
        mut self,
        ending: Ending,
        write: impl FnOnce(&Results, Option<SweepEpisodes>) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        self.progress.done();
        let stop = stop_assignment();
        for (_, request) in std::mem::take(&mut self.held) {
            let _ = respond(&request, stop);
        }
        let _ = self.wake_workers.notify();
        if !matches!(ending, Ending::Complete) {
            for child in &self.children {
                super::workers::terminate(child.pid);
            }
        }
        // Every job is in and none can come back: the results are final.
        let written = match ending {
            Ending::Complete => Some(
                self.setup
                    .journal
                    .sync()
                    .context("syncing the journal")
                    .and_then(|()| write(&self.setup.results, self.setup.episodes.take())),
            ),
            _ => None,
        };
        // Answer whoever still asks, until every child has exited.
        let deadline = Instant::now() + GRACE;
        while !self.children.is_empty() && Instant::now() < deadline {
            if let Ok(Some(request)) = self.server.receive() {
                let _ = respond(&request, stop);
                let _ = self.wake_workers.notify();
            }
            self.children
                .retain_mut(|c| !matches!(c.child.try_wait(), Ok(Some(_))));
            // Not node.wait: after a termination request it no longer sleeps.
            std::thread::sleep(Duration::from_millis(1));
        }
        // Whoever is left is stopped by dropping it.
        self.children.clear();
        let synced = self.setup.journal.sync();
        let Coordinator {
            setup,
            scope,
            node,
            server,
            wake_workers,
            wake_me,
            publishers,
            ..
        } = self;
        // Close every port and the node before tidying the directories they lived in.
        drop((publishers, server, wake_workers, wake_me, node));
        drop(scope);
        let results = setup.results;
        synced.context("syncing the journal")?;
        match ending {
            Ending::Complete => written.expect("written when complete"),
            Ending::Interrupted => Err(anyhow::Error::new(Interrupted(format!(
                "sweep interrupted; {} of {} runs are done and journaled, {}",
                results.runs_done, results.runs_wanted, setup.resume_hint
            )))),
            Ending::Failed(e) => Err(e.context(format!(
                "sweep failed; {} of {} runs are done and journaled",
                results.runs_done, results.runs_wanted
            ))),
        }
    }
}

fn stop_assignment() -> Assignment {
    Assignment {
        kind: ASSIGN_STOP,
        _pad: 0,
        // SAFETY: a JobSpec is plain numbers and bytes, for which all zeros is a valid value.
        job: unsafe { std::mem::zeroed() },
    }
}

fn respond(request: &Request, assignment: Assignment) -> anyhow::Result<()> {
    request
        .loan_uninit()
        .map_err(|e| anyhow!("cannot loan a response: {e:?}"))?
        .write_payload(assignment)
        .send()
        .map_err(|e| anyhow!("cannot send a response: {e:?}"))?;
    Ok(())
}
