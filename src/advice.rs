//! Advice over shared memory (the protocol is in `irlab_schemas::advice`): the apprentice's side,
//! an `AdviceChannel` for the external-advice engine, and the advisor's side that
//! `irlab advisor` and `irlab human-proxy` serve with. Also the frozen-trainer teacher of
//! Algorithm 4 and of the teaching strategies as an answering function.

use crate::engine::Strategy;
use crate::engine::external::{AdviceChannel, Stopped};
use crate::ipc::{Ipc, MAX_WORKERS, Scope};
use crate::rng::{Chance, high};
use crate::task::{ACTING_STATES, ACTIONS};
use anyhow::anyhow;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseFactory;
use irlab_schemas::advice::{
    ADVISE_ME, AdviceAnswer, AdviceQuery, CRITIQUE, MAY_DECLINE, NO_ADVICE, RIGHT, WRONG,
};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Apprentices (run threads, sweep workers) one experiment's advice service admits.
const MAX_APPRENTICES: usize = MAX_WORKERS + 16;
/// Advisors attached at once.
pub const MAX_ADVISORS: usize = 8;
/// Requests an apprentice keeps out. Two let the advisor answer one while the apprentice steps
/// the environments the other answered; iceoryx2 sizes every client-server connection for the
/// requests a client may keep out, so each one more makes connecting slower (BENCHMARKS.md).
pub const REQUESTS_IN_FLIGHT: usize = 2;
/// How long an apprentice with nothing to step looks for answers before it sleeps: an advisor
/// that is awake answers within a few microseconds, a sleeping one takes a wake-up.
const SPIN: Duration = Duration::from_micros(20);
/// How often an apprentice removes what crashed advisors left (so it sees who is there).
const CLEANUP_EVERY: Duration = Duration::from_millis(250);
/// Event id of both advice events.
const EVENT: usize = 1;
/// Answers an advisor's response holds without growing (a request holds at most one question
/// per environment of the apprentice's batch).
const RESPONSE_SLICE: usize = 1024;

/// The experiment parameters that belong to the teacher: with an external advisor they are
/// the advisor's own (`irlab advisor --consistency C --threshold t`), never the apprentice's.
pub const TEACHER_PARAMS: &[&str] = &["consistency", "threshold", "bad_advice"];

pub type AdviceService = RequestResponseFactory<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;
type Pending = PendingResponse<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;
pub type AdviceRequest = ActiveRequest<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>;

fn name(text: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(text).map_err(|e| anyhow!("service name {text}: {e:?}"))
}

/// The advice service of the experiment `node` belongs to.
pub fn advice_service(node: &Node<Ipc>) -> anyhow::Result<AdviceService> {
    advice_service_for(node, REQUESTS_IN_FLIGHT)
}

/// The advice service, made (if this node is the first) for apprentices keeping `in_flight`
/// requests out.
fn advice_service_for(node: &Node<Ipc>, in_flight: usize) -> anyhow::Result<AdviceService> {
    node.service_builder(&name("irlab/advice")?)
        .request_response::<[AdviceQuery], [AdviceAnswer]>()
        .max_clients(MAX_APPRENTICES)
        .max_servers(MAX_ADVISORS)
        .max_nodes(MAX_APPRENTICES + MAX_ADVISORS + 8)
        .max_active_requests_per_client(in_flight + 1)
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

/// A request out: its questions (ids in increasing order) and how many are still open.
struct Out {
    pending: Pending,
    ids: Vec<u64>,
    open: usize,
    /// An advisor took the request (a request shows as disconnected until one does).
    taken: bool,
}

/// The apprentice's end: sends questions, collects answers. Questions of one round go out at
/// once when no request is out, else with the next request, which takes every question
/// waiting; buffers are made once and reused, so nothing is allocated per question.
pub struct AdviceClient<'n> {
    node: &'n Node<Ipc>,
    scope: &'n Scope,
    service: AdviceService,
    client: Client<Ipc, [AdviceQuery], (), [AdviceAnswer], ()>,
    asked: Notifier<Ipc>,
    answered: Listener<Ipc>,
    out: Vec<Out>,
    /// Id lists of finished requests, for the next ones.
    spare: Vec<Vec<u64>>,
    /// Questions waiting for a request, ids in increasing order.
    queued: Vec<AdviceQuery>,
    requests: u64,
    /// Requests kept out at most.
    in_flight: usize,
    /// Advisors attached when last looked.
    advisors_seen: usize,
    /// Questions waiting that make a request worth sending while another is out.
    eager: usize,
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
        Self::keeping_out(node, scope, batch, wait_when_alone, REQUESTS_IN_FLIGHT)
    }

    /// An apprentice's end that keeps up to `in_flight` requests out (the benchmark of the
    /// connection cost; the service must be made by it, or for at least as many).
    pub fn keeping_out(
        node: &'n Node<Ipc>,
        scope: &'n Scope,
        batch: usize,
        wait_when_alone: bool,
        in_flight: usize,
    ) -> anyhow::Result<Self> {
        let in_flight = in_flight.max(1);
        let service = advice_service_for(node, in_flight)?;
        let client = service
            .client_builder()
            .initial_max_slice_len(batch.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_active_requests(in_flight)
            // An advisor that died with a full buffer must not block the apprentice: the
            // question then times out.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| anyhow!("cannot ask for advice: {e:?}"))?;
        let asked = crate::ipc::notifier(&event(node, "request")?, EVENT)?;
        let answered = crate::ipc::listener(&event(node, "answer")?)?;
        let advisors_seen = advisors_attached(&service);
        Ok(AdviceClient {
            node,
            scope,
            service,
            client,
            asked,
            answered,
            out: Vec::with_capacity(in_flight),
            spare: (0..in_flight)
                .map(|_| Vec::with_capacity(batch.max(1)))
                .collect(),
            queued: Vec::with_capacity(batch.max(1)),
            requests: 0,
            in_flight,
            advisors_seen,
            eager: (batch / 8).max(1),
            last_cleanup: Instant::now(),
            wait_when_alone,
        })
    }

    pub fn advisors(&self) -> usize {
        advisors_attached(&self.service)
    }

    /// Sends every waiting question in one request, if a request is free (and an advisor is
    /// there to take it).
    fn send(&mut self) {
        if self.queued.is_empty() || self.out.len() >= self.in_flight || self.advisors() == 0 {
            return;
        }
        let request = match self.client.loan_slice_uninit(self.queued.len()) {
            Ok(request) => request,
            Err(_) => {
                // The memory of requests an advisor that died still held comes back once the
                // connection to it is gone: look again (here, and every cleanup period).
                let _ = self.client.update_connections();
                let Ok(request) = self.client.loan_slice_uninit(self.queued.len()) else {
                    return;
                };
                request
            }
        };
        let Ok(pending) = request.write_from_slice(&self.queued).send() else {
            return;
        };
        if pending.number_of_server_connections() == 0 {
            // Every advisor's buffer was full (they lag behind with requests the apprentice
            // has given up): nobody has the request, yet it would show as held. The questions
            // wait for the next try.
            return;
        }
        let mut ids = self.spare.pop().unwrap_or_default();
        ids.clear();
        ids.extend(self.queued.iter().map(|q| q.id));
        self.queued.clear();
        self.out.push(Out {
            pending,
            open: ids.len(),
            ids,
            taken: false,
        });
        self.requests += 1;
        let _ = self.asked.notify();
    }

    /// Now and then, removes what crashed advisors left, so that a dead one does not look
    /// attached.
    fn tidy_now_and_then(&mut self) {
        if self.last_cleanup.elapsed() >= CLEANUP_EVERY {
            self.scope.clean_dead_nodes();
            // Takes back the memory of requests sent to advisors that died (another thread of
            // the process may have cleaned them up).
            let _ = self.client.update_connections();
            self.last_cleanup = Instant::now();
        }
    }

    /// Drops requests whose questions are all closed.
    fn release(&mut self) {
        let mut i = 0;
        while i < self.out.len() {
            if self.out[i].open == 0 {
                let out = self.out.swap_remove(i);
                self.spare.push(out.ids);
            } else {
                i += 1;
            }
        }
    }
}

impl AdviceChannel for AdviceClient<'_> {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        self.tidy_now_and_then();
        if !self.wait_when_alone && self.advisors() == 0 {
            return false;
        }
        // Ids stay in increasing order (`forget` searches them); questions asked again are
        // older than those waiting.
        let in_order = queries.is_sorted_by_key(|q| q.id)
            && self
                .queued
                .last()
                .zip(queries.first())
                .is_none_or(|(last, first)| last.id < first.id);
        self.queued.extend_from_slice(queries);
        if !in_order {
            self.queued.sort_unstable_by_key(|q| q.id);
        }
        // With no request out the advisor is idle: give it these now. With one out, send a
        // second once enough questions wait, so that the advisor finds it when it is done.
        if self.out.is_empty() || self.queued.len() >= self.eager {
            self.send();
        }
        true
    }

    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>) {
        self.tidy_now_and_then();
        // An advisor left (or died and was cleaned up). Its requests may be held by no one
        // else: an advisor that lags behind with a full buffer misses requests (DiscardData),
        // and one that never received a request still shows as holding it. So every request
        // out is given up, and the apprentice asks its open questions again.
        let advisors = self.advisors();
        let one_left = advisors < self.advisors_seen;
        self.advisors_seen = advisors;
        for out in &mut self.out {
            // Whether the advisors still hold the request, asked before taking the answers: an
            // advisor sends its last answers and then lets go, so answers sent before it let
            // go are seen below.
            let connected = out.pending.is_connected();
            while let Ok(Some(response)) = out.pending.receive() {
                out.taken = true;
                answers.extend_from_slice(response.payload());
            }
            out.taken |= connected;
            if (out.taken && !connected) || one_left {
                // Every advisor that took the request is gone: nobody will answer it.
                abandoned.extend_from_slice(&out.ids);
                out.open = 0;
            }
        }
        if !self.wait_when_alone && self.advisors() == 0 {
            for out in &mut self.out {
                abandoned.extend_from_slice(&out.ids);
                out.open = 0;
            }
            abandoned.extend(self.queued.drain(..).map(|q| q.id));
        }
        self.release();
    }

    fn can_ask_again(&self) -> bool {
        self.wait_when_alone || self.advisors() > 0
    }

    fn forget(&mut self, ids: &[u64]) {
        for &id in ids {
            if let Some(out) = self.out.iter_mut().find(|o| {
                o.ids.first().is_some_and(|&f| f <= id) && o.ids.binary_search(&id).is_ok()
            }) {
                out.open -= 1;
            } else if let Ok(at) = self.queued.binary_search_by_key(&id, |q| q.id) {
                // Timed out before it was sent.
                self.queued.remove(at);
            }
        }
        self.release();
    }

    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        self.send();
        let spin_until = (Instant::now() + SPIN).min(until);
        while Instant::now() < spin_until {
            if self.out.iter().any(|o| o.pending.has_response()) {
                return Ok(());
            }
            std::hint::spin_loop();
        }
        // Wake at least every cleanup period, to notice advisors that died.
        let timeout = until
            .saturating_duration_since(Instant::now())
            .min(CLEANUP_EVERY);
        if !self.out.iter().any(|o| o.pending.has_response()) {
            crate::ipc::sleep_on(&self.answered, timeout);
        }
        if !crate::ipc::wait(self.node, Duration::ZERO) {
            return Err(Stopped);
        }
        Ok(())
    }

    fn requests(&self) -> u64 {
        self.requests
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
        Self::attach_for(scope, name, REQUESTS_IN_FLIGHT)
    }

    /// Attaches an advisor to a service made for apprentices keeping `in_flight` requests out
    /// (the benchmark of the connection cost; iceoryx2 refuses to open a service for more).
    pub fn attach_for(scope: &Scope, name: &str, in_flight: usize) -> anyhow::Result<AdviceServer> {
        let node = scope.node(name)?;
        let service = advice_service_for(&node, in_flight.max(1))?;
        let server = service
            .server_builder()
            .initial_max_slice_len(RESPONSE_SLICE)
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

    /// Waits up to `timeout` for questions, sleeping on the request event (after looking for
    /// a moment without sleeping: an apprentice that just got answers asks again within
    /// microseconds); false once the process is asked to stop.
    pub fn wait(&self, timeout: Duration) -> bool {
        let spin_until = Instant::now() + SPIN.min(timeout);
        while Instant::now() < spin_until {
            if self.server.has_requests().unwrap_or(true) {
                return crate::ipc::wait(&self.node, Duration::ZERO);
            }
            std::hint::spin_loop();
        }
        crate::ipc::sleep_on(&self.requests, timeout);
        crate::ipc::wait(&self.node, Duration::ZERO)
    }

    /// Waits for questions by looking for them without sleeping, up to `timeout`: for an
    /// advisor that owns a core (`--poll`). False once the process is asked to stop.
    pub fn poll(&self, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if self.server.has_requests().unwrap_or(true) {
                return true;
            }
            std::hint::spin_loop();
        }
        // Read the notifications that came meanwhile, and look for a signal.
        let _ = self.requests.try_wait(|_| {});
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
        self.answer_with(request, answers.len(), |i| answers[i])
    }

    /// Answers `n` questions of `request` in one response, the `i`-th answer `answer(i)`,
    /// written in place in shared memory. False if the apprentice no longer listens.
    pub fn answer_with(
        &self,
        request: &AdviceRequest,
        n: usize,
        answer: impl FnMut(usize) -> AdviceAnswer,
    ) -> bool {
        if n == 0 {
            return request.is_connected();
        }
        let sent = request
            .loan_slice_uninit(n)
            .map(|r| r.write_from_fn(answer).send().is_ok())
            .unwrap_or(false);
        if sent {
            let _ = self.answered.notify();
        }
        sent
    }
}

/// The trainer's view of one state under one set of afforded actions.
#[derive(Debug, Clone, Copy, Default)]
struct View {
    best: u8,
    worst: u8,
    /// I_T(s) ≥ t over these actions.
    important: bool,
    /// There is something to advise (an acting state with an afforded action).
    any: bool,
}

/// What an advisor remembers of one run: the budget it has left and, for `predictive`, the
/// action it last saw executed in each state.
#[derive(Debug, Clone, Copy)]
struct RunMemory {
    budget: Option<u64>,
    last: [u8; ACTING_STATES],
}

/// Runs an advisor keeps memories of before it forgets the oldest half: runs in progress at
/// once are at most the apprentices' batches, far fewer.
const REMEMBERED_RUNS: usize = 1 << 20;

/// The frozen trainer as an external teacher (Algorithm 4 and the teaching strategies on the
/// advisor's side): the best afforded action with probability C, else the worst, from a seeded
/// stream of its own (one draw per advice or label given, in arrival order). For questions that
/// it may decline (`MAY_DECLINE`) it applies its strategy — `early` advises every step,
/// `importance` where I_T(s) ≥ t, `mistake` there when the proposed action is not its best,
/// `predictive` there when the action it last saw executed in the state (its own advice when
/// it advised, else the proposed one) is not its best; `joint` answers a student's question
/// only in an important state whose proposed action is not its best. Its budget is per
/// (point, run). Critiques are labelled right iff the action taken is its best, flipped with
/// probability 1 − C.
pub struct TrainerAdvisor {
    /// The trainer's view of every (state, afforded set).
    views: Box<[[View; 256]; ACTING_STATES]>,
    strategy: Strategy,
    budget: Option<u64>,
    consistency: Chance,
    rng: Xoshiro256PlusPlus,
    /// Per (point, run), when the strategy needs memory; two generations, the older dropped
    /// when the newer is full.
    runs: [HashMap<(u32, u64), RunMemory>; 2],
}

impl TrainerAdvisor {
    /// `q` is the trainer's table (46 × 8); `threshold` is t (unused by strategies without it).
    pub fn new(q: &[f32], consistency: f64, seed: u64) -> TrainerAdvisor {
        TrainerAdvisor::with_strategy(q, consistency, seed, Strategy::Random, None, 0.0)
    }

    pub fn with_strategy(
        q: &[f32],
        consistency: f64,
        seed: u64,
        strategy: Strategy,
        budget: Option<u64>,
        threshold: f64,
    ) -> TrainerAdvisor {
        let mut views = Box::new([[View::default(); 256]; ACTING_STATES]);
        for (s, row_views) in views.iter_mut().enumerate() {
            let row = &q[s * ACTIONS..(s + 1) * ACTIONS];
            for (mask, view) in row_views.iter_mut().enumerate() {
                let mask = mask as u8;
                let (best, worst) = crate::trainer::best_and_worst(row, mask);
                *view = View {
                    best,
                    worst,
                    important: crate::engine::teach::gap(row, mask) as f64 >= threshold,
                    any: mask != 0,
                };
            }
        }
        TrainerAdvisor {
            views,
            strategy,
            budget,
            consistency: Chance::new(consistency),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            runs: [HashMap::new(), HashMap::new()],
        }
    }

    /// The best and worst action of `state` over the actions in `afforded` (as the built-in
    /// advisor chooses them); `None` if there is nothing to advise.
    pub fn best_and_worst(&self, state: u8, afforded: u8) -> Option<(u8, u8)> {
        let v = self.views.get(state as usize)?[afforded as usize];
        v.any.then_some((v.best, v.worst))
    }

    fn consistent(&mut self) -> bool {
        self.consistency.hits(high(self.rng.next_u64()))
    }

    /// The memory of the run a query is from.
    fn memory(&mut self, q: &AdviceQuery) -> &mut RunMemory {
        let key = (q.point, q.run);
        if !self.runs[0].contains_key(&key) {
            let memory = self.runs[1].remove(&key).unwrap_or(RunMemory {
                budget: self.budget,
                last: [NO_ADVICE; ACTING_STATES],
            });
            if self.runs[0].len() >= REMEMBERED_RUNS {
                self.runs[1] = std::mem::take(&mut self.runs[0]);
            }
            self.runs[0].insert(key, memory);
        }
        self.runs[0].get_mut(&key).expect("inserted")
    }

    pub fn answer(&mut self, query: &AdviceQuery) -> AdviceAnswer {
        AdviceAnswer::new(query.id, self.decide(query))
    }

    fn decide(&mut self, q: &AdviceQuery) -> u8 {
        let Some(&v) = self
            .views
            .get(q.state as usize)
            .map(|views| &views[q.afforded as usize])
            .filter(|v| v.any)
        else {
            return NO_ADVICE;
        };
        if q.kind == CRITIQUE {
            let right = (q.proposed == v.best) == self.consistent();
            return if right { RIGHT } else { WRONG };
        }
        let mistake = v.important && q.proposed != v.best;
        let strategy = self.strategy;
        let wants = match (q.kind, strategy) {
            (ADVISE_ME, Strategy::Joint) => mistake,
            (MAY_DECLINE, Strategy::Importance) => v.important,
            (MAY_DECLINE, Strategy::Mistake) => mistake,
            (MAY_DECLINE, Strategy::Predictive) => {
                let last = self.memory(q).last[q.state as usize];
                v.important && last != v.best
            }
            _ => true,
        };
        let needs_memory = self.budget.is_some() || strategy == Strategy::Predictive;
        let mut action = NO_ADVICE;
        if wants && (!needs_memory || self.memory(q).budget != Some(0)) {
            action = if self.consistent() { v.best } else { v.worst };
            if needs_memory && let Some(left) = self.memory(q).budget.as_mut() {
                *left -= 1;
            }
        }
        if strategy == Strategy::Predictive && q.kind == MAY_DECLINE {
            let seen = if action == NO_ADVICE {
                q.proposed
            } else {
                action
            };
            self.memory(q).last[q.state as usize] = seen;
        }
        action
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
        traffic.merge(&t);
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
