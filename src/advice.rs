//! Advice over shared memory (the protocol is in `irlab_schemas::advice`): the apprentice's side,
//! an `AdviceChannel` for the external-advice engine, and the advisor's side that
//! `irlab advisor` and `irlab human-proxy` serve with. Also the frozen-trainer advisor of
//! Algorithm 4 as an answering function.

use crate::engine::external::{AdviceChannel, Stopped};
use crate::ipc::{Ipc, MAX_WORKERS, Scope};
use crate::rng::{Chance, high};
use crate::task::ACTIONS;
use anyhow::anyhow;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseFactory;
use irlab_schemas::advice::{AdviceAnswer, AdviceQuery};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use std::collections::{HashSet, VecDeque};
use std::time::{Duration, Instant};

/// Apprentices (run threads, sweep workers) one experiment's advice service admits.
const MAX_APPRENTICES: usize = MAX_WORKERS + 16;
/// Advisors attached at once.
pub const MAX_ADVISORS: usize = 8;
/// Requests an apprentice keeps out; more questions wait for one to complete. One: iceoryx2
/// sizes every client-server connection for the requests a client may keep out, and with 20 a
/// client took 770 000 page faults to connect, more than the questions it saved.
const REQUESTS_IN_FLIGHT: usize = 1;
/// How often an apprentice removes what crashed advisors left (so it sees who is there).
const CLEANUP_EVERY: Duration = Duration::from_millis(250);
/// Event id of both advice events.
const EVENT: usize = 1;

pub type AdviceService = RequestResponseFactory<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;
type Pending = PendingResponse<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;
pub type AdviceRequest = ActiveRequest<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;

fn name(text: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(text).map_err(|e| anyhow!("service name {text}: {e:?}"))
}

/// The advice service of the experiment `node` belongs to.
pub fn advice_service(node: &Node<Ipc>) -> anyhow::Result<AdviceService> {
    node.service_builder(&name("irlab/advice")?)
        .request_response::<[AdviceQuery], [AdviceAnswer]>()
        .max_clients(MAX_APPRENTICES)
        .max_servers(MAX_ADVISORS)
        .max_nodes(MAX_APPRENTICES + MAX_ADVISORS + 8)
        .max_active_requests_per_client(REQUESTS_IN_FLIGHT + 1)
        .max_response_buffer_size(4)
        .enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the advice service: {e:?}"))
}

fn event(node: &Node<Ipc>, which: &str) -> anyhow::Result<crate::ipc::WakeService> {
    node.service_builder(&name(&format!("irlab/advice-{which}"))?)
        .event()
        .max_listeners(MAX_APPRENTICES + MAX_ADVISORS)
        .max_notifiers(MAX_APPRENTICES + MAX_ADVISORS)
        .max_nodes(MAX_APPRENTICES + MAX_ADVISORS + 8)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the advice {which} events: {e:?}"))
}

/// Advisors attached to the experiment of `node`'s service right now.
pub fn advisors_attached(service: &AdviceService) -> usize {
    service.dynamic_config().number_of_servers()
}

/// A request out and the questions in it still open.
struct Out {
    pending: Pending,
    open: HashSet<u64>,
    /// An advisor took the request (a request shows as disconnected until one does).
    taken: bool,
}

/// The apprentice's end: sends questions, collects answers.
pub struct AdviceClient<'n> {
    node: &'n Node<Ipc>,
    scope: &'n Scope,
    service: AdviceService,
    client: Client<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>,
    asked: Notifier<Ipc>,
    answered: Listener<Ipc>,
    out: Vec<Out>,
    /// Questions waiting for a request to complete.
    queued: VecDeque<AdviceQuery>,
    last_cleanup: Instant,
    /// With no advisor attached, let questions wait for their deadline (an advisor may come)
    /// instead of timing them out at once.
    wait_when_alone: bool,
}

impl<'n> AdviceClient<'n> {
    pub fn new(
        node: &'n Node<Ipc>,
        scope: &'n Scope,
        batch: usize,
        wait_when_alone: bool,
    ) -> anyhow::Result<Self> {
        let service = advice_service(node)?;
        let client = service
            .client_builder()
            .initial_max_slice_len(batch.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_active_requests(REQUESTS_IN_FLIGHT)
            // An advisor that died with a full buffer must not block the apprentice: the
            // question then times out.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| anyhow!("cannot ask for advice: {e:?}"))?;
        let asked = crate::ipc::notifier(&event(node, "request")?, EVENT)?;
        let answered = crate::ipc::listener(&event(node, "answer")?)?;
        Ok(AdviceClient {
            node,
            scope,
            service,
            client,
            asked,
            answered,
            out: Vec::new(),
            queued: VecDeque::new(),
            last_cleanup: Instant::now(),
            wait_when_alone,
        })
    }

    pub fn advisors(&self) -> usize {
        advisors_attached(&self.service)
    }

    /// Sends queued questions while requests are free (and an advisor is there to take them).
    fn flush(&mut self) {
        if self.advisors() == 0 {
            return;
        }
        while !self.queued.is_empty() && self.out.len() < REQUESTS_IN_FLIGHT {
            let n = self
                .queued
                .len()
                .min(self.client.initial_max_slice_len().max(1) * 4);
            let batch: Vec<AdviceQuery> = self.queued.drain(..n).collect();
            let Ok(request) = self.client.loan_slice_uninit(batch.len()) else {
                self.queued.extend(batch);
                return;
            };
            match request.write_from_slice(&batch).send() {
                Ok(pending) => {
                    self.out.push(Out {
                        pending,
                        open: batch.iter().map(|q| q.id).collect(),
                        taken: false,
                    });
                    let _ = self.asked.notify();
                }
                Err(_) => {
                    self.queued.extend(batch);
                    return;
                }
            }
        }
    }
}

impl AdviceClient<'_> {
    /// Now and then, removes what crashed advisors left, so that a dead one does not look
    /// attached.
    fn tidy_now_and_then(&mut self) {
        if self.last_cleanup.elapsed() >= CLEANUP_EVERY {
            self.scope.clean_dead_nodes();
            self.last_cleanup = Instant::now();
        }
    }
}

impl AdviceChannel for AdviceClient<'_> {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        self.tidy_now_and_then();
        if self.advisors() == 0 && !self.wait_when_alone {
            return false;
        }
        self.queued.extend(queries.iter().copied());
        self.flush();
        true
    }

    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>) {
        self.tidy_now_and_then();
        for out in &mut self.out {
            // Whether the advisors still hold the request, asked before taking the answers: an
            // advisor sends its last answers and then lets go, so answers sent before it let
            // go are seen below.
            let connected = out.pending.is_connected();
            while let Ok(Some(response)) = out.pending.receive() {
                out.taken = true;
                for answer in response.payload() {
                    out.open.remove(&answer.id);
                    answers.push(*answer);
                }
            }
            out.taken |= connected;
            if out.taken && !connected {
                // Every advisor that took the request is gone: nobody will answer it.
                abandoned.extend(out.open.drain());
            }
        }
        if self.advisors() == 0 && !self.wait_when_alone {
            for out in &mut self.out {
                abandoned.extend(out.open.drain());
            }
            abandoned.extend(self.queued.drain(..).map(|q| q.id));
        }
        self.out.retain(|o| !o.open.is_empty());
        self.flush();
    }

    fn forget(&mut self, ids: &[u64]) {
        for out in &mut self.out {
            for id in ids {
                out.open.remove(id);
            }
        }
        self.queued.retain(|q| !ids.contains(&q.id));
        self.out.retain(|o| !o.open.is_empty());
        self.flush();
    }

    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        // Wake at least every cleanup period, to notice advisors that died.
        let timeout = until
            .saturating_duration_since(Instant::now())
            .min(CLEANUP_EVERY);
        let _ = self.answered.timed_wait(|_| {}, timeout);
        if !crate::ipc::wait(self.node, Duration::ZERO) {
            return Err(Stopped);
        }
        Ok(())
    }
}

/// The advisor's end: receives requests, sends answers.
pub struct AdviceServer {
    node: Node<Ipc>,
    _service: AdviceService,
    server: Server<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>,
    requests: Listener<Ipc>,
    answered: Notifier<Ipc>,
}

impl AdviceServer {
    /// Attaches an advisor named `name` to the experiment of `scope`.
    pub fn attach(scope: &Scope, name: &str) -> anyhow::Result<AdviceServer> {
        let node = scope.node(name)?;
        let service = advice_service(&node)?;
        let server = service
            .server_builder()
            .initial_max_slice_len(64)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            // Nor an apprentice that died with a full buffer the advisor.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| anyhow!("cannot serve advice (at most {MAX_ADVISORS} advisors): {e:?}"))?;
        let requests = crate::ipc::listener(&event(&node, "request")?)?;
        let answered = crate::ipc::notifier(&event(&node, "answer")?, EVENT)?;
        Ok(AdviceServer {
            node,
            _service: service,
            server,
            requests,
            answered,
        })
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// Waits up to `timeout` for questions; false once the process is asked to stop.
    pub fn wait(&self, timeout: Duration) -> bool {
        let _ = self.requests.timed_wait(|_| {}, timeout);
        crate::ipc::wait(&self.node, Duration::ZERO)
    }

    /// The next request that arrived, if any.
    pub fn receive(&self) -> anyhow::Result<Option<AdviceRequest>> {
        self.server
            .receive()
            .map_err(|e| anyhow!("cannot receive advice requests: {e:?}"))
    }

    /// Sends answers to (some of) the questions of `request`. False if the apprentice no longer
    /// listens (its questions timed out, or it is gone).
    pub fn answer(&self, request: &AdviceRequest, answers: &[AdviceAnswer]) -> bool {
        if answers.is_empty() {
            return request.is_connected();
        }
        let sent = request
            .loan_slice_uninit(answers.len())
            .map(|r| r.write_from_slice(answers).send().is_ok())
            .unwrap_or(false);
        if sent {
            let _ = self.answered.notify();
        }
        sent
    }
}

/// Algorithm 4 as an advisor: the trainer's best afforded action with probability C, else the
/// worst, from a seeded stream of its own (one draw per question, in arrival order).
pub struct TrainerAdvisor {
    q: Vec<f32>,
    consistency: Chance,
    rng: Xoshiro256PlusPlus,
}

impl TrainerAdvisor {
    pub fn new(q: &[f32], consistency: f64, seed: u64) -> TrainerAdvisor {
        TrainerAdvisor {
            q: q.to_vec(),
            consistency: Chance::new(consistency),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    /// The best and worst action of `state` over the actions in `afforded` (as the built-in
    /// advisor chooses them); `None` if there is nothing to advise.
    pub fn best_and_worst(&self, state: u8, afforded: u8) -> Option<(u8, u8)> {
        let row = self
            .q
            .get(state as usize * ACTIONS..(state as usize + 1) * ACTIONS)?;
        (afforded != 0 && (state as usize) < crate::task::ACTING_STATES)
            .then(|| crate::trainer::best_and_worst(row, afforded))
    }

    pub fn answer(&mut self, query: &AdviceQuery) -> AdviceAnswer {
        let Some((best, worst)) = self.best_and_worst(query.state, query.afforded) else {
            return AdviceAnswer::new(query.id, irlab_schemas::advice::NO_ADVICE);
        };
        let consistent = self.consistency.hits(high(self.rng.next_u64()));
        AdviceAnswer::new(query.id, if consistent { best } else { worst })
    }
}

/// Waits until an advisor is attached to the experiment of `scope` (with `wait`), or says
/// clearly that none is.
pub fn require_advisor(scope: &Scope, wait: bool) -> anyhow::Result<()> {
    let none_attached = || {
        crate::error::input_error(format!(
            "no external advisor is attached to {dir}: start `irlab advisor --trainer FILE --attach {dir}` or `irlab human-proxy --attach {dir}` first, or pass --wait-for-advisor",
            dir = scope.dir.display()
        ))
    };
    // An advisor makes the directory before it attaches: with none, there is none to ask.
    if !wait && !scope.dir.exists() {
        return Err(none_attached());
    }
    let node = scope.node(&format!("irlab-check-{}", std::process::id()))?;
    let service = advice_service(&node)?;
    let mut told = false;
    while advisors_attached(&service) == 0 {
        if !wait {
            return Err(none_attached());
        }
        if !told {
            eprintln!(
                "waiting for an advisor to attach to {} …",
                scope.dir.display()
            );
            told = true;
        }
        if !crate::ipc::wait(&node, Duration::from_millis(50)) {
            return Err(crate::error::Interrupted(
                "interrupted while waiting for an advisor".into(),
            )
            .into());
        }
        scope.clean_dead_nodes();
    }
    Ok(())
}

/// Runs `runs` of `exp` on `threads` threads, each asking the advisors of `scope` from a node
/// of its own; returns one sink per thread and the advice traffic of all of them.
#[allow(clippy::too_many_arguments)]
pub fn run_threads<S: crate::engine::Sink + Send>(
    scope: &Scope,
    exp: &crate::engine::Experiment,
    runs: std::ops::Range<u64>,
    threads: usize,
    batch: usize,
    external: &crate::engine::external::ExternalAdvice,
    wait_when_alone: bool,
    make_sink: impl Fn() -> S + Sync,
) -> anyhow::Result<(Vec<S>, crate::engine::external::AdviceTraffic)> {
    let queue = UntilStopped(crate::engine::parallel::RangeQueue::new(runs));
    let results: Vec<anyhow::Result<(S, crate::engine::external::AdviceTraffic)>> =
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads.max(1))
                .map(|i| {
                    let (queue, make_sink) = (&queue, &make_sink);
                    s.spawn(move || {
                        let node =
                            scope.node(&format!("irlab-apprentice-{}-{i}", std::process::id()))?;
                        let mut client = AdviceClient::new(&node, scope, batch, wait_when_alone)?;
                        let mut sink = make_sink();
                        let traffic = crate::engine::external::run(
                            exp,
                            batch,
                            queue,
                            &mut sink,
                            &mut client,
                            external,
                        )
                        .map_err(|Stopped| {
                            anyhow::Error::new(crate::error::Interrupted(
                                "interrupted while waiting for advice; nothing was written".into(),
                            ))
                        })?;
                        Ok((sink, traffic))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("an apprentice thread panicked"))
                .collect()
        });
    let interrupted = || {
        anyhow::Error::new(crate::error::Interrupted(
            "interrupted while waiting for advice; nothing was written".into(),
        ))
    };
    let mut sinks = Vec::new();
    let mut traffic = crate::engine::external::AdviceTraffic::default();
    if crate::ipc::stop_requested() {
        return Err(interrupted());
    }
    for r in results {
        let (sink, t) = r?;
        sinks.push(sink);
        traffic.latencies.merge(&t.latencies);
        traffic.late_or_duplicate += t.late_or_duplicate;
    }
    Ok((sinks, traffic))
}

/// Hands out runs until this process is asked to stop: every apprentice thread then leaves,
/// whether or not it was the one whose wait saw the signal.
struct UntilStopped(crate::engine::parallel::RangeQueue);

impl crate::engine::batch::RunQueue for UntilStopped {
    fn next_run(&self) -> Option<u64> {
        if crate::ipc::stop_requested() {
            return None;
        }
        self.0.next_run()
    }
}
