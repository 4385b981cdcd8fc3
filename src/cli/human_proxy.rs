//! `irlab human-proxy`: a person at a terminal acting as the trainer of a running experiment —
//! advising an action, or labelling the action taken right or wrong (critique, `--advice
//! advise`) — or, with `--simulate`, a stand-in for one (consistency, response latency,
//! attention lapses and fatigue) for tests and benchmarks. Every question and answer goes to a
//! JSON-lines log.

use super::input_error;
use crate::advice::{AdviceRequest, AdviceServer, TrainerAdvisor};
use crate::inputs::{self, ResolvedAffordances, TrainerChoice};
use crate::ipc::Scope;
use crate::task::{self, Action};
use crate::trainer::Trainer;
use irlab_schemas::advice::{
    AdviceAnswer, AdviceQuery, CRITIQUE, MAY_DECLINE, NO_ADVICE, RIGHT, WRONG,
};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use serde::Serialize;
use std::collections::VecDeque;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime};

#[derive(Debug, Clone, clap::Args)]
pub struct HumanProxyArgs {
    /// The output directory of the experiment to advise (`irlab run` or `irlab sweep --out`).
    #[arg(long)]
    pub attach: PathBuf,
    /// The JSON-lines log of every question and answer.
    #[arg(long, default_value = "human-proxy.jsonl")]
    pub log: PathBuf,
    /// Stand in for a person instead of asking one.
    #[arg(long)]
    pub simulate: bool,
    /// --simulate: consistency C, the probability of advising the best action (else the worst).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub consistency: f64,
    /// --simulate: response latency in milliseconds (the mean, for the random distributions).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub latency_ms: f64,
    /// --simulate: how the latency varies: fixed, exponential or uniform (0 to twice the mean).
    #[arg(long, default_value = "fixed", value_parser = ["fixed", "exponential", "uniform"])]
    pub latency_dist: String,
    /// --simulate: probability of an attention lapse — the question goes unanswered.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub lapse: f64,
    /// --simulate: fatigue — the probability of answering falls by the factor e^(−F) every
    /// 1000 questions.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub fatigue: f64,
    /// --simulate: seed of the stand-in's decisions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// --simulate: what the stand-in knows of the task [default: the embedded default trainer].
    #[arg(long)]
    pub trainer: Option<PathBuf>,
}

/// One line of the log.
#[derive(Serialize)]
struct LogLine<'a> {
    /// Seconds since the Unix epoch.
    time: f64,
    id: u64,
    run: u64,
    point: u32,
    episode: u32,
    step: u32,
    state: u8,
    situation: &'a str,
    /// `advise me`, `may decline` or `critique`.
    kind: &'a str,
    /// The action about to be taken (with `critique`: the action taken).
    proposed: &'a str,
    afforded: &'a [&'a str],
    /// The advised action (or `right`/`wrong` to a critique), `null` for "let it be"; absent
    /// if never answered.
    #[serde(skip_serializing_if = "Option::is_none")]
    answer: Option<Option<&'a str>>,
    /// `answered`, `let it be`, `lapse`, or `dropped` (the apprentice stopped waiting).
    outcome: &'a str,
    latency_ms: f64,
}

struct Log {
    file: std::io::BufWriter<std::fs::File>,
    /// Every state in words, made once.
    situations: Vec<String>,
}

impl Log {
    fn open(path: &std::path::Path) -> anyhow::Result<Log> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| input_error(format!("--log {}: {e}", path.display())))?;
        Ok(Log {
            file: std::io::BufWriter::new(file),
            situations: (0..=u8::MAX).map(task::describe_state).collect(),
        })
    }

    fn write(
        &mut self,
        q: &AdviceQuery,
        answer: Option<u8>,
        outcome: &str,
        since: Instant,
    ) -> anyhow::Result<()> {
        let name = |a: u8| match a {
            RIGHT => "right",
            WRONG => "wrong",
            a => Action::from_code(a).map_or("?", |a| a.name()),
        };
        let mut names = [""; task::ACTIONS];
        let mut count = 0;
        for a in (0..task::ACTIONS as u8).filter(|a| q.afforded >> a & 1 == 1) {
            names[count] = name(a);
            count += 1;
        }
        let line = LogLine {
            time: SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            id: q.id,
            run: q.run,
            point: q.point,
            episode: q.episode,
            step: q.step,
            state: q.state,
            situation: &self.situations[q.state as usize],
            kind: match q.kind {
                CRITIQUE => "critique",
                MAY_DECLINE => "may decline",
                _ => "advise me",
            },
            proposed: Action::from_code(q.proposed).map_or("?", |a| a.name()),
            afforded: &names[..count],
            answer: match outcome {
                "answered" | "let it be" => Some(answer.filter(|&a| a != NO_ADVICE).map(name)),
                _ => None,
            },
            outcome,
            latency_ms: since.elapsed().as_secs_f64() * 1000.0,
        };
        serde_json::to_writer(&mut self.file, &line)?;
        self.file.write_all(b"\n")?;
        Ok(())
    }

    /// Writes what is buffered: after every answer of a person, after every response of the
    /// stand-in.
    fn flush(&mut self) -> anyhow::Result<()> {
        self.file.flush()?;
        Ok(())
    }
}

fn afforded(mask: u8) -> Vec<u8> {
    (0..task::ACTIONS as u8)
        .filter(|a| mask >> a & 1 == 1)
        .collect()
}

/// A question taken in, with the request it came in.
struct Question {
    query: AdviceQuery,
    request: usize,
    arrived: Instant,
}

/// Requests held until their questions are answered (or the apprentice stops waiting).
struct Requests {
    held: Vec<Option<(AdviceRequest, usize)>>,
}

impl Requests {
    fn take_in(&mut self, request: AdviceRequest, into: &mut VecDeque<Question>) {
        // The place of a request already finished, else a new one.
        let index = self
            .held
            .iter()
            .position(Option::is_none)
            .unwrap_or(self.held.len());
        let now = Instant::now();
        for q in request.payload() {
            into.push_back(Question {
                query: *q,
                request: index,
                arrived: now,
            });
        }
        let open = request.payload().len();
        if index == self.held.len() {
            self.held.push(Some((request, open)));
        } else {
            self.held[index] = Some((request, open));
        }
    }

    fn connected(&self, index: usize) -> bool {
        self.held[index]
            .as_ref()
            .is_some_and(|(r, _)| r.is_connected())
    }

    /// Sends one answer; releases the request once all its questions are done.
    fn answer(&mut self, server: &AdviceServer, q: &Question, action: Option<u8>) -> bool {
        let answers: Vec<AdviceAnswer> = action
            .map(|a| AdviceAnswer::new(q.query.id, a))
            .into_iter()
            .collect();
        self.answer_many(server, q.request, &answers, 1)
    }

    /// Sends answers to questions of request `index` in one response (the apprentice buffers
    /// only a few responses per request); `done` questions of it are finished with this.
    fn answer_many(
        &mut self,
        server: &AdviceServer,
        index: usize,
        answers: &[AdviceAnswer],
        done: usize,
    ) -> bool {
        let Some((request, open)) = self.held[index].as_mut() else {
            return false;
        };
        let sent = server.answer(request, answers);
        *open -= done.min(*open);
        if *open == 0 {
            self.held[index] = None;
        }
        sent
    }
}

pub fn run(args: HumanProxyArgs) -> anyhow::Result<()> {
    for (name, v) in [("consistency", args.consistency), ("lapse", args.lapse)] {
        if !(0.0..=1.0).contains(&v) {
            return Err(input_error(format!("--{name} {v}: must be in [0, 1]")));
        }
    }
    for (name, v) in [("latency-ms", args.latency_ms), ("fatigue", args.fatigue)] {
        if !v.is_finite() || v < 0.0 {
            return Err(input_error(format!("--{name} {v}: must be at least 0")));
        }
    }
    // A person answers within a day; longer cannot be waited for (nor held as a deadline).
    const DAY_MS: f64 = 86_400_000.0;
    if args.latency_ms > DAY_MS {
        return Err(input_error(format!(
            "--latency-ms {}: at most {DAY_MS} (a day)",
            args.latency_ms
        )));
    }
    // What the stand-in knows, checked before anything is made.
    let trainer = match (&args.trainer, args.simulate) {
        (_, false) => None,
        (Some(path), true) => Some(Trainer::load(path).map_err(input_error)?),
        (None, true) => Some(
            inputs::resolve_trainer(
                &TrainerChoice::Default,
                &ResolvedAffordances::oracle(),
                crate::params::Reading::Text,
            )?
            .trainer,
        ),
    };
    std::fs::create_dir_all(&args.attach)?;
    // Tidied on every way out; made before the node so that it outlives it.
    let scope = Scope::enter(&args.attach)?;
    let mut log = Log::open(&args.log)?;
    let server = AdviceServer::attach(&scope, &format!("irlab-human-{}", std::process::id()))?;
    match &trainer {
        Some(trainer) => simulate(&args, &server, &mut log, trainer),
        None => interact(&args, &server, &mut log),
    }
}

/// A stand-in for a person: answers each question after a latency, like the trainer with
/// consistency C, unless attention lapses.
fn simulate(
    args: &HumanProxyArgs,
    server: &AdviceServer,
    log: &mut Log,
    trainer: &Trainer,
) -> anyhow::Result<()> {
    let mut knowledge = TrainerAdvisor::new(trainer.q(), args.consistency, args.seed);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed ^ 0x5eed);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut requests = Requests { held: Vec::new() };
    // Questions in order of when their answer is due.
    let mut due: Vec<(Instant, Question, Option<u8>)> = Vec::new();
    let mut seen = 0u64;
    eprintln!(
        "human-proxy (simulated): consistency {}, latency {} ms ({}), lapse {}, fatigue {}",
        args.consistency, args.latency_ms, args.latency_dist, args.lapse, args.fatigue
    );
    // At zero latency every request is answered at once, in one response.
    let mut answers: Vec<AdviceAnswer> = Vec::new();
    let mut lapsed: Vec<bool> = Vec::new();
    loop {
        if args.latency_ms == 0.0 {
            if !server.wait(Duration::from_millis(100)) {
                return Ok(());
            }
            while let Some(request) = server.receive()? {
                let arrived = Instant::now();
                answers.clear();
                lapsed.clear();
                for q in request.payload() {
                    seen += 1;
                    let attention =
                        (1.0 - args.lapse) * (-args.fatigue * seen as f64 / 1000.0).exp();
                    let lapse = unit() >= attention;
                    lapsed.push(lapse);
                    if !lapse {
                        answers.push(knowledge.answer(q));
                    }
                }
                let sent = server.answer(&request, &answers);
                let mut given = answers.iter();
                for (q, &lapse) in request.payload().iter().zip(&lapsed) {
                    if lapse {
                        log.write(q, None, "lapse", arrived)?;
                        continue;
                    }
                    let action = given.next().expect("an answer per question").action;
                    let outcome = match (sent, action) {
                        (false, _) => "dropped",
                        (true, NO_ADVICE) => "let it be",
                        (true, _) => "answered",
                    };
                    log.write(q, Some(action), outcome, arrived)?;
                }
                log.flush()?;
            }
            continue;
        }
        let next_due = due.iter().map(|(t, _, _)| *t).min();
        let timeout = next_due.map_or(Duration::from_millis(100), |t| {
            t.saturating_duration_since(Instant::now())
        });
        if !server.wait(timeout.min(Duration::from_millis(100))) {
            return Ok(());
        }
        let mut incoming = VecDeque::new();
        while let Some(request) = server.receive()? {
            requests.take_in(request, &mut incoming);
        }
        for q in incoming {
            seen += 1;
            let attention = (1.0 - args.lapse) * (-args.fatigue * seen as f64 / 1000.0).exp();
            if unit() >= attention {
                log.write(&q.query, None, "lapse", q.arrived)?;
                log.flush()?;
                requests.answer(server, &q, None);
                continue;
            }
            let latency = match args.latency_dist.as_str() {
                "exponential" => -args.latency_ms * (1.0 - unit()).ln(),
                "uniform" => 2.0 * args.latency_ms * unit(),
                _ => args.latency_ms,
            };
            let action = knowledge.answer(&q.query).action;
            let at = q.arrived + Duration::from_secs_f64(latency / 1000.0);
            due.push((at, q, Some(action)));
        }
        let now = Instant::now();
        let (ready, waiting): (Vec<_>, Vec<_>) = due.into_iter().partition(|(t, _, _)| *t <= now);
        due = waiting;
        // One response per request with every answer due now.
        let mut by_request: Vec<(usize, Vec<Question>, Vec<AdviceAnswer>)> = Vec::new();
        for (_, q, action) in ready {
            let answer = AdviceAnswer::new(q.query.id, action.unwrap_or(NO_ADVICE));
            match by_request.iter_mut().find(|(r, _, _)| *r == q.request) {
                Some((_, questions, answers)) => {
                    questions.push(q);
                    answers.push(answer);
                }
                None => by_request.push((q.request, vec![q], vec![answer])),
            }
        }
        for (index, questions, answers) in by_request {
            let sent = requests.answer_many(server, index, &answers, questions.len());
            let outcome = if sent { "answered" } else { "dropped" };
            for (q, a) in questions.iter().zip(&answers) {
                let outcome = if sent && a.action == NO_ADVICE {
                    "let it be"
                } else {
                    outcome
                };
                log.write(&q.query, Some(a.action), outcome, q.arrived)?;
            }
            log.flush()?;
        }
    }
}

/// A person at the terminal: one question at a time.
fn interact(args: &HumanProxyArgs, server: &AdviceServer, log: &mut Log) -> anyhow::Result<()> {
    let (lines, input) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            if lines.send(line).is_err() {
                break;
            }
        }
    });
    let mut out = std::io::stdout();
    writeln!(
        out,
        "irlab human-proxy: advising {}. For each question type the number of an action to advise it (or, when asked whether the action taken was right, y or n), Enter to let the apprentice go on, q to quit.",
        args.attach.display()
    )?;
    writeln!(out, "Waiting for questions …")?;
    out.flush()?;
    let mut requests = Requests { held: Vec::new() };
    let mut queue: VecDeque<Question> = VecDeque::new();
    let mut shown: Option<u64> = None;
    loop {
        if !server.wait(Duration::from_millis(50)) {
            return Ok(());
        }
        while let Some(request) = server.receive()? {
            requests.take_in(request, &mut queue);
        }
        // Questions the apprentice stopped waiting for.
        while let Some(q) = queue.front() {
            if requests.connected(q.request) {
                break;
            }
            let q = queue.pop_front().expect("a front question");
            log.write(&q.query, None, "dropped", q.arrived)?;
            log.flush()?;
            if shown == Some(q.query.id) {
                writeln!(out, "(the apprentice stopped waiting for that question)")?;
                shown = None;
            }
        }
        let Some(q) = queue.front() else {
            continue;
        };
        let actions = afforded(q.query.afforded);
        if shown != Some(q.query.id) {
            show(&mut out, &q.query, &actions, queue.len() - 1)?;
            shown = Some(q.query.id);
        }
        let line = match input.try_recv() {
            Ok(line) => line,
            Err(mpsc::TryRecvError::Empty) => continue,
            Err(mpsc::TryRecvError::Disconnected) => return Ok(()), // stdin closed
        };
        let line = line.trim();
        let critique = q.query.kind == CRITIQUE;
        let choice = match line {
            "q" | "Q" => return Ok(()),
            "" => Some(None),
            "y" | "Y" if critique => Some(Some(RIGHT)),
            "n" | "N" if critique => Some(Some(WRONG)),
            _ if critique => None,
            n => n
                .parse::<usize>()
                .ok()
                .filter(|&k| (1..=actions.len()).contains(&k))
                .map(|k| Some(actions[k - 1])),
        };
        let Some(action) = choice else {
            if critique {
                writeln!(
                    out,
                    "'{line}' is neither y nor n; Enter gives no label, q quits."
                )?;
            } else {
                writeln!(
                    out,
                    "'{line}' is not one of 1–{}; Enter lets it be, q quits.",
                    actions.len()
                )?;
            }
            out.flush()?;
            continue;
        };
        let q = queue.pop_front().expect("a front question");
        let answer = action.unwrap_or(NO_ADVICE);
        let sent = requests.answer(server, &q, Some(answer));
        let outcome = match (sent, action) {
            (false, _) => "dropped",
            (true, None) => "let it be",
            (true, Some(_)) => "answered",
        };
        log.write(&q.query, Some(answer), outcome, q.arrived)?;
        log.flush()?;
        writeln!(out, "→ {outcome}")?;
        shown = None;
    }
}

fn show(
    out: &mut impl Write,
    q: &AdviceQuery,
    actions: &[u8],
    waiting: usize,
) -> std::io::Result<()> {
    let situation =
        task::situation(q.state).map_or_else(|| task::describe_state(q.state), |s| s.describe());
    writeln!(
        out,
        "\n── question {} ({waiting} more waiting) ── run {}, episode {}, step {}",
        q.id,
        q.run,
        q.episode + 1,
        q.step
    )?;
    writeln!(out, "Situation: {situation}")?;
    let proposed = Action::from_code(q.proposed).map_or("?", |a| a.name());
    if q.kind == CRITIQUE {
        writeln!(out, "The apprentice did: {proposed}")?;
        write!(
            out,
            "Was that right? y (right) or n (wrong), Enter for no label, q to quit: "
        )?;
        return out.flush();
    }
    writeln!(out, "The apprentice is about to: {proposed}")?;
    if q.kind == MAY_DECLINE {
        writeln!(out, "(It did not ask: advise only if you want to.)")?;
    }
    writeln!(out, "Afforded actions:")?;
    for (i, &a) in actions.iter().enumerate() {
        let name = Action::ALL[a as usize].name();
        let mark = if a == q.proposed {
            "   (its choice)"
        } else {
            ""
        };
        writeln!(out, "  {}) {name}{mark}", i + 1)?;
    }
    write!(
        out,
        "Advise [1-{}], Enter to let it be, q to quit: ",
        actions.len()
    )?;
    out.flush()
}
