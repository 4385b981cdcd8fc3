//! `irlab.run`: one experiment in this process, exactly as `irlab run` computes it.
//!
//! The keywords become (key, TOML value) pairs and go through `sweep::plan::experiment`, the
//! parser and checks of a sweep file's `[params]`; inputs are resolved with `inputs`, the
//! experiment built with `ExperimentSpec::build` and stepped by the batch engine (or the
//! external-advice engine) on engine threads while the calling thread, with the GIL released,
//! watches for Python signals and answers questions for a Python advisor. Results leave as the
//! CSV rows the library writes (`results::episode_cells`, `results::run_cells`), so their
//! columns are the library's.

use crate::convert;
use crate::table;
use irlab::advice::{self, AdviceClient};
use irlab::engine::batch::{self, RunQueue};
use irlab::engine::external::{self, AdviceChannel, AdviceTraffic, ExternalAdvice, Stopped};
use irlab::engine::parallel::{DEFAULT_BATCH, RangeQueue};
use irlab::engine::{Experiment, Method};
use irlab::inputs::{self, ResolvedAffordances};
use irlab::ipc::Scope;
use irlab::output::Cells;
use irlab::params::{check_runs, defaults};
use irlab::results::{self, RunRecords, Tallies};
use irlab::sweep::plan::{self, Advisor};
use irlab::task::{self, ACTIONS};
use irlab_schemas::advice::{AdviceAnswer, AdviceQuery, NO_ADVICE};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// How often the calling thread looks for Python signals while the engines step.
const TICK: Duration = Duration::from_millis(20);

/// What a Python advisor is asked: one environment's situation and the action it is about to
/// take. `run` and `episode` are 0-based; `step` counts the actions taken so far.
#[pyclass(frozen, get_all, module = "irlab")]
struct Question {
    state: u8,
    /// The afforded action codes (a list: `u8`s would reach Python as bytes).
    afforded: Vec<u32>,
    proposed: u8,
    run: u64,
    episode: u32,
    step: u32,
}

#[pymethods]
impl Question {
    /// The state in words.
    #[getter]
    fn description(&self) -> String {
        task::describe_state(self.state)
    }

    fn __repr__(&self) -> String {
        format!(
            "Question(state={}, afforded={:?}, proposed={}, run={}, episode={}, step={})",
            self.state, self.afforded, self.proposed, self.run, self.episode, self.step
        )
    }
}

impl Question {
    fn of(q: &AdviceQuery) -> Question {
        Question {
            state: q.state,
            afforded: (0..ACTIONS as u32)
                .filter(|a| q.afforded >> a & 1 == 1)
                .collect(),
            proposed: q.proposed,
            run: q.run,
            episode: q.episode,
            step: q.step,
        }
    }
}

/// Hands out runs until told to stop: a stopped experiment finishes the runs it has started.
struct StopQueue<'a> {
    inner: RangeQueue,
    stop: &'a AtomicBool,
}

impl RunQueue for StopQueue<'_> {
    fn next_run(&self) -> Option<u64> {
        if self.stop.load(Ordering::Relaxed) {
            return None;
        }
        self.inner.next_run()
    }
}

/// What engine threads tell the calling thread.
enum Message {
    /// Questions of one engine thread for the Python advisor.
    Asked {
        thread: usize,
        queries: Vec<AdviceQuery>,
    },
    /// An engine thread has finished.
    Done,
}

/// The advice channel to a Python callable: questions go to the calling thread, which holds
/// the GIL to call it, and answers come back as they are given — so deadlines, late answers
/// and rejections are those of any external advisor.
struct PythonChannel<'a> {
    thread: usize,
    to_caller: Sender<Message>,
    answers: Receiver<AdviceAnswer>,
    arrived: Vec<AdviceAnswer>,
    stop: &'a AtomicBool,
}

impl AdviceChannel for PythonChannel<'_> {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        // Once stopped, questions are accepted and never answered: every environment ends up
        // waiting, and `wait` ends the run.
        if !self.stop.load(Ordering::Relaxed) {
            let _ = self.to_caller.send(Message::Asked {
                thread: self.thread,
                queries: queries.to_vec(),
            });
        }
        true
    }

    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, _abandoned: &mut Vec<u64>) {
        answers.append(&mut self.arrived);
        answers.extend(self.answers.try_iter());
    }

    fn forget(&mut self, _ids: &[u64]) {}

    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(Stopped);
        }
        let timeout = until.saturating_duration_since(Instant::now()).min(TICK);
        if let Ok(answer) = self.answers.recv_timeout(timeout) {
            self.arrived.push(answer);
        }
        if self.stop.load(Ordering::Relaxed) {
            return Err(Stopped);
        }
        Ok(())
    }
}

/// An advice channel that also ends its run when the experiment is stopped.
struct Stoppable<'a, C> {
    inner: C,
    stop: &'a AtomicBool,
}

impl<C: AdviceChannel> AdviceChannel for Stoppable<'_, C> {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        self.inner.ask(queries)
    }
    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>) {
        self.inner.collect(answers, abandoned)
    }
    fn forget(&mut self, ids: &[u64]) {
        self.inner.forget(ids)
    }
    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(Stopped);
        }
        self.inner.wait(until.min(Instant::now() + TICK))?;
        if self.stop.load(Ordering::Relaxed) {
            return Err(Stopped);
        }
        Ok(())
    }
}

/// Tells the calling thread that an engine thread has finished, however it ends.
struct Finished(Sender<Message>);

impl Drop for Finished {
    fn drop(&mut self) {
        let _ = self.0.send(Message::Done);
    }
}

/// Who answers an `irl` experiment's questions.
enum Answerer<'py> {
    Builtin,
    /// A Python callable, in this process.
    Python(Bound<'py, PyAny>),
    /// Advisors attached to the output directory over shared memory.
    Attached {
        scope: Box<Scope>,
        wait: bool,
    },
}

type RunSink = (Tallies, Option<RunRecords>);
type ThreadResult = anyhow::Result<Option<(RunSink, AdviceTraffic)>>;

/// Everything `run` needs besides the Python side.
struct Work<'a> {
    exp: &'a Experiment,
    runs: u64,
    threads: usize,
    batch: usize,
    per_run: bool,
    timeout: Duration,
}

/// Steps the runs on `threads` engine threads; the calling thread keeps the GIL only to look
/// for signals and to call a Python advisor. Returns the merged results, or the exception that
/// stopped them (KeyboardInterrupt, the advisor's).
fn step_all(
    py: Python<'_>,
    work: &Work<'_>,
    answerer: &Answerer<'_>,
) -> PyResult<(Tallies, RunRecords, AdviceTraffic)> {
    let stop = AtomicBool::new(false);
    let queue = StopQueue {
        inner: RangeQueue::new(0..work.runs),
        stop: &stop,
    };
    let (to_caller, asked) = mpsc::channel::<Message>();
    let mut answer_senders = Vec::new();
    let mut answer_receivers = Vec::new();
    for _ in 0..work.threads {
        let (s, r) = mpsc::channel::<AdviceAnswer>();
        answer_senders.push(s);
        answer_receivers.push(Some(r));
    }
    let settings = ExternalAdvice {
        timeout: work.timeout,
        point: 0,
    };
    let mut failure: Option<PyErr> = None;
    let results: Vec<ThreadResult> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..work.threads)
            .map(|thread| {
                let to_caller = to_caller.clone();
                let answers = answer_receivers[thread].take().expect("one per thread");
                let (queue, stop, settings) = (&queue, &stop, &settings);
                let attached = match answerer {
                    Answerer::Attached { scope, wait } => Some(((**scope).clone(), *wait)),
                    _ => None,
                };
                let python = matches!(answerer, Answerer::Python(_));
                s.spawn(move || -> ThreadResult {
                    let mut sink: RunSink = (
                        Tallies::new(work.exp.episodes),
                        work.per_run.then(RunRecords::default),
                    );
                    let done = to_caller.clone();
                    let _done = Finished(done);
                    let traffic = if python {
                        let mut channel = PythonChannel {
                            thread,
                            to_caller,
                            answers,
                            arrived: Vec::new(),
                            stop,
                        };
                        external::run(
                            work.exp,
                            work.batch,
                            queue,
                            &mut sink,
                            &mut channel,
                            settings,
                        )
                    } else if let Some((scope, wait)) = attached {
                        drop(to_caller);
                        let node = scope
                            .node(&format!("irlab-apprentice-{}-{thread}", std::process::id()))?;
                        let client = AdviceClient::new(&node, &scope, work.batch, wait)?;
                        let mut channel = Stoppable {
                            inner: client,
                            stop,
                        };
                        external::run(
                            work.exp,
                            work.batch,
                            queue,
                            &mut sink,
                            &mut channel,
                            settings,
                        )
                    } else {
                        drop(to_caller);
                        batch::run(work.exp, work.batch, queue, &mut sink);
                        Ok(AdviceTraffic::default())
                    };
                    match traffic {
                        Ok(traffic) if !stop.load(Ordering::Relaxed) => Ok(Some((sink, traffic))),
                        // Stopped: what the threads did is incomplete, and not returned.
                        _ => {
                            stop.store(true, Ordering::Relaxed);
                            Ok(None)
                        }
                    }
                })
            })
            .collect();
        // Serve until every engine thread has said it finished.
        let mut asked = asked;
        let mut finished = 0;
        while finished < work.threads {
            // The receiver goes with the closure that waits without the GIL, and comes back.
            let (back, message) = py.detach(move || {
                let message = asked.recv_timeout(TICK);
                (asked, message)
            });
            asked = back;
            match message {
                Ok(Message::Done) => finished += 1,
                Ok(Message::Asked { thread, queries }) => {
                    if let Answerer::Python(callable) = answerer {
                        for query in &queries {
                            if stop.load(Ordering::Relaxed) {
                                break;
                            }
                            match ask_python(py, callable, query) {
                                Ok(action) => {
                                    let _ = answer_senders[thread]
                                        .send(AdviceAnswer::new(query.id, action));
                                }
                                Err(e) => {
                                    failure.get_or_insert(e);
                                    stop.store(true, Ordering::Relaxed);
                                }
                            }
                        }
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => unreachable!("the caller holds a sender"),
            }
            if let Err(e) = py.check_signals() {
                failure.get_or_insert(e);
                stop.store(true, Ordering::Relaxed);
            }
        }
        handles
            .into_iter()
            .map(|h| h.join().expect("an engine thread panicked"))
            .collect()
    });
    let mut tallies = Tallies::new(work.exp.episodes);
    let mut records = RunRecords::default();
    let mut traffic = AdviceTraffic::default();
    let mut stopped = false;
    for result in results {
        match result.map_err(crate::py_error)? {
            Some(((t, r), tr)) => {
                tallies.merge(&t);
                if let Some(r) = r {
                    records.records.extend(r.records);
                }
                traffic.latencies.merge(&tr.latencies);
                traffic.late_or_duplicate += tr.late_or_duplicate;
            }
            None => stopped = true,
        }
    }
    if let Some(e) = failure {
        return Err(e);
    }
    if stopped {
        return Err(PyRuntimeError::new_err("the experiment stopped early"));
    }
    Ok((tallies, records, traffic))
}

/// Asks the Python advisor one question: its answer as an advice code. None is "no advice";
/// an integer is an action (one not afforded is rejected, as from any advisor).
fn ask_python(py: Python<'_>, callable: &Bound<'_, PyAny>, query: &AdviceQuery) -> PyResult<u8> {
    let answer = callable.call1((Bound::new(py, Question::of(query))?,))?;
    if answer.is_none() {
        return Ok(NO_ADVICE);
    }
    let action: i64 = answer.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "the advisor returned {}; it must return an action code (0..7) or None",
            answer.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })?;
    // Anything but an action code is an answer naming no afforded action: rejected.
    Ok(if (0..ACTIONS as i64).contains(&action) {
        action as u8
    } else {
        ACTIONS as u8
    })
}

/// CSV text of rows, with the library's header and cells.
fn csv_text<T>(
    header: &[&str],
    rows: impl IntoIterator<Item = T>,
    fill: impl Fn(&mut Cells, &T),
) -> String {
    let mut text = header.join(",");
    text.push('\n');
    for row in rows {
        fill(&mut Cells::new(&mut text), &row);
        text.push('\n');
    }
    text
}

fn columns<'py>(py: Python<'py>, text: &str, what: &str) -> PyResult<Bound<'py, PyAny>> {
    let columns = table::parse(text, what).map_err(PyRuntimeError::new_err)?;
    Ok(table::to_python(py, &columns)?.into_any())
}

/// `run(params, runs, seed, threads, batch, per_run, advisor, out, force, wait_for_advisor)`:
/// `params` are (key, value) pairs as in a sweep file's `[params]`; `advisor` a callable when a
/// Python function advises (`params` then say `advisor = "external"`). Returns a dict of
/// `episodes` and `runs` (typed columns), `config` and `summary`.
#[pyfunction]
#[pyo3(signature = (params, runs=None, seed=None, threads=None, batch=None, per_run=false, advisor=None, out=None, force=false, wait_for_advisor=false))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    params: Vec<(String, Bound<'py, PyAny>)>,
    runs: Option<u64>,
    seed: Option<u64>,
    threads: Option<usize>,
    batch: Option<usize>,
    per_run: bool,
    advisor: Option<Bound<'py, PyAny>>,
    out: Option<std::path::PathBuf>,
    force: bool,
    wait_for_advisor: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let runs = runs.unwrap_or(defaults::RUNS);
    let seed = seed.unwrap_or(defaults::SEED);
    check_runs(runs).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let threads =
        threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if threads == 0 {
        return Err(PyValueError::new_err("threads = 0: must be at least 1"));
    }
    let batch = batch.unwrap_or(DEFAULT_BATCH);
    if batch == 0 {
        return Err(PyValueError::new_err("batch = 0: must be at least 1"));
    }
    let pairs = params
        .iter()
        .map(|(k, v)| Ok((k.clone(), convert::to_toml(k, v)?)))
        .collect::<PyResult<Vec<_>>>()?;
    let cwd = std::env::current_dir().map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let point = plan::experiment(&pairs, seed, &cwd).map_err(PyValueError::new_err)?;
    let external = match point.advisor {
        Some(Advisor::External { timeout_ms }) => Some(Duration::from_millis(timeout_ms)),
        _ => None,
    };
    if advisor.is_some() && external.is_none() {
        return Err(PyValueError::new_err(
            "advisor: a callable advisor applies only to method irl",
        ));
    }
    if let Some(out) = &out {
        irlab::output::prepare_dir(out, force).map_err(|e| PyValueError::new_err(e.to_string()))?;
    }
    let answerer = match (&advisor, external) {
        (Some(callable), _) => {
            if !callable.is_callable() {
                return Err(PyTypeError::new_err(
                    "advisor: give \"builtin\", \"external\" or a callable",
                ));
            }
            Answerer::Python(callable.clone())
        }
        (None, Some(_)) => {
            let Some(out) = &out else {
                return Err(PyValueError::new_err(
                    "advisor = \"external\": give out=DIR, the directory external advisors attach to (irlab advisor --attach DIR)",
                ));
            };
            let scope = Scope::for_dir(out).map_err(crate::py_error)?;
            crate::signals::keep_handlers(&scope).map_err(crate::py_error)?;
            Answerer::Attached {
                scope: Box::new(scope),
                wait: wait_for_advisor,
            }
        }
        (None, None) => Answerer::Builtin,
    };

    // Inputs, as the CLI resolves them (`rl` chooses from every action: no affordances).
    let affordances = py
        .detach(|| match &point.affordances {
            Some(choice) => inputs::resolve_affordances(choice).map_err(|e| e.to_string()),
            None => Ok(ResolvedAffordances::oracle()),
        })
        .map_err(PyValueError::new_err)?;
    let trainer = match &point.trainer {
        Some(choice) => Some(
            py.detach(|| inputs::resolve_trainer(choice, &affordances, point.spec.reading))
                .map_err(|e| PyValueError::new_err(e.to_string()))?,
        ),
        None => None,
    };
    let exp = point
        .spec
        .build(
            affordances.affordances,
            trainer.as_ref().map(|t| t.trainer.q()),
        )
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let dead = exp.dead_ends();
    if !dead.is_empty() {
        let warning = py.get_type::<pyo3::exceptions::PyRuntimeWarning>();
        PyErr::warn(
            py,
            warning.as_any(),
            &std::ffi::CString::new(format!(
                "the affordances allow no action in states {dead:?}; episodes that reach one end as truncated"
            ))?,
            1,
        )?;
    }
    if let Answerer::Attached { scope, wait } = &answerer {
        wait_for_advisors(py, scope, *wait)?;
    }

    let work = Work {
        exp: &exp,
        runs,
        threads,
        batch,
        per_run,
        timeout: external.unwrap_or_default(),
    };
    let start = Instant::now();
    let outcome = step_all(py, &work, &answerer);
    if let Answerer::Attached { scope, .. } = &answerer {
        scope.tidy();
    }
    let (tallies, records, traffic) = outcome?;
    let wall_seconds = start.elapsed().as_secs_f64();

    let result = PyDict::new(py);
    let scan = tallies.scan();
    let episodes = csv_text(&results::EPISODE_COLUMNS, &scan.rows, |cells, row| {
        results::episode_cells(cells, row)
    });
    result.set_item("episodes", columns(py, &episodes, "episodes")?)?;
    let runs_text = per_run.then(|| {
        csv_text(&results::RUN_COLUMNS, records.into_rows(), |cells, row| {
            results::run_cells(cells, row)
        })
    });
    if let Some(runs) = &runs_text {
        result.set_item("runs", columns(py, runs, "runs")?)?;
    }
    let threshold_steps = point
        .spec
        .threshold_steps
        .unwrap_or(irlab::params::defaults::THRESHOLD_STEPS);
    let metrics = csv_text(
        &results::SUMMARY_COLUMNS,
        [scan.summary(threshold_steps)],
        |cells, row| results::summary_cells(cells, row, threshold_steps),
    );
    result.set_item("metrics", columns(py, &metrics, "summary")?)?;
    if !scan.evals.is_empty() {
        let evals = csv_text(&results::EVAL_COLUMNS, &scan.evals, |cells, row| {
            results::eval_cells(cells, row)
        });
        result.set_item("evals", columns(py, &evals, "evals")?)?;
    }
    if let Some(out) = &out {
        // The files of `irlab run`, by the library's one writer.
        results::write_experiment(out, &tallies, threshold_steps)
            .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
        if let Some(runs) = &runs_text {
            irlab::output::write_atomic(&out.join("runs.csv"), runs.as_bytes()).map_err(|e| {
                PyRuntimeError::new_err(format!("writing {}: {e}", out.join("runs.csv").display()))
            })?;
        }
    }

    let config = PyDict::new(py);
    config.set_item("runs", runs)?;
    config.set_item("seed", seed)?;
    for (key, value) in point.columns() {
        config.set_item(key, convert::cell(py, &value)?)?;
    }
    config.set_item("threads", threads)?;
    config.set_item("batch", batch)?;
    let provenance = |p: &irlab_schemas::manifest::Provenance| -> PyResult<Bound<'py, PyAny>> {
        let value = toml::Value::try_from(p).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        convert::to_python(py, &value)
    };
    if point.affordances.is_some() {
        config.set_item(
            "affordances_provenance",
            provenance(&affordances.provenance_noted())?,
        )?;
    }
    if let Some(t) = &trainer {
        config.set_item("trainer_provenance", provenance(&t.provenance)?)?;
    }
    result.set_item("config", config)?;

    let summary = PyDict::new(py);
    let total = tallies.total();
    summary.set_item("env_steps", total.steps)?;
    summary.set_item("wall_seconds", wall_seconds)?;
    if point.spec.method == Method::Irl {
        let advice = irlab::cli::advice_summary(
            &total,
            external.map(|_| &traffic),
            match point.advisor {
                Some(Advisor::External { timeout_ms }) => Some(timeout_ms),
                _ => None,
            },
        );
        let mut value =
            toml::Value::try_from(&advice).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        if advisor.is_some()
            && let toml::Value::Table(t) = &mut value
        {
            t.insert("advisor".into(), "python".into());
        }
        summary.set_item("advice", convert::to_python(py, &value)?)?;
    }
    result.set_item("summary", summary)?;
    Ok(result)
}

/// Refuses to start without an attached advisor, or (with `wait`) waits for one while Python
/// signals can still interrupt.
fn wait_for_advisors(py: Python<'_>, scope: &Scope, wait: bool) -> PyResult<()> {
    loop {
        let found = py.detach(|| advice::require_advisor(scope, false));
        match found {
            Ok(()) => return Ok(()),
            Err(e) if !wait => return Err(crate::py_error(e)),
            Err(_) => {
                py.check_signals()?;
                py.detach(|| std::thread::sleep(Duration::from_millis(50)));
            }
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Question>()?;
    m.add_function(wrap_pyfunction!(run, m)?)
}
