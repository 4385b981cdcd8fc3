//! `irlab run`: one experiment on this machine's cores.

use super::write_toml;
use super::{ExperimentFlags, SpecArgs, input_error, parse_method};
use crate::advice;
use crate::engine::external::ExternalAdvice;
use crate::engine::parallel::{DEFAULT_BATCH, run_threads};
use crate::engine::{Experiment, Method};
use crate::inputs::{self, AffordanceChoice, ResolvedAffordances, TrainerChoice};
use crate::ipc::Scope;
use crate::output::{self, Intent, OutputDir};
use crate::params::{ExperimentSpec, check_runs, defaults};
use crate::progress;
use crate::results::advice_summary;
use crate::results::{self, RunRecords, Tallies};
use irlab_schemas::files::TRAINER_VERSION;
use irlab_schemas::manifest::{Execution, ExperimentParams, RunManifest, Versions};
use std::path::{Path, PathBuf};
use std::time::Duration;
use std::time::Instant;

#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// rl (classic SARSA), aff (SARSA over the afforded actions) or irl (aff with a trainer's advice).
    #[arg(long, value_parser = parse_method)]
    pub method: Method,
    /// Independent runs, each with a fresh Q-table and its own random stream.
    #[arg(long, default_value_t = defaults::RUNS)]
    pub runs: u64,
    /// Episodes per run.
    #[arg(long, default_value_t = defaults::EPISODES)]
    pub episodes: u32,
    /// Seed of the experiment; run r draws from a stream derived from (seed, r).
    #[arg(long, default_value_t = defaults::SEED)]
    pub seed: u64,
    #[command(flatten)]
    pub params: SpecArgs<ExperimentFlags>,
    /// irl: trainer file from `irlab train-trainer` [default: the embedded default trainer].
    #[arg(long)]
    pub trainer: Option<PathBuf>,
    /// aff, irl: learned (the network trained on what rl agents observed, as in the paper),
    /// oracle (the task's own rules) or a model file from `irlab train-affordances`
    /// [default: learned].
    #[arg(long)]
    pub affordances: Option<String>,
    /// irl: who advises — builtin (the frozen trainer, Algorithm 4) or external (an attached
    /// `irlab advisor`, `irlab human-proxy` or any program speaking the advice protocol).
    #[arg(long, default_value = "builtin", value_parser = ["builtin", "external"])]
    pub advisor: String,
    /// irl with --advisor external: how long an environment waits for an answer before it
    /// keeps its own action.
    #[arg(long, default_value_t = 1000)]
    pub advice_timeout_ms: u64,
    /// irl with --advisor external: wait for an advisor to attach instead of refusing to start,
    /// and while none is attached let questions wait for their deadline (one may come) instead
    /// of timing them out at once.
    #[arg(long)]
    pub wait_for_advisor: bool,
    /// Threads [default: the number of cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Environments each thread steps in lockstep.
    #[arg(long, default_value_t = DEFAULT_BATCH)]
    pub batch: usize,
    /// Also write runs.csv: every episode of every run.
    #[arg(long)]
    pub per_run: bool,
    /// Output directory (must not hold results yet, unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite results in a non-empty output directory.
    #[arg(long)]
    pub force: bool,
}

impl RunArgs {
    fn spec(&self) -> anyhow::Result<ExperimentSpec> {
        let mut spec = ExperimentSpec {
            method: self.method,
            episodes: self.episodes,
            seed: self.seed,
            ..ExperimentSpec::default()
        };
        self.params.apply(&mut spec)?;
        Ok(spec)
    }
}

/// The number of threads to use when the user does not say.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let spec = args.spec()?;
    spec.validate().map_err(|e| input_error(e.as_flag()))?;
    check_runs(args.runs).map_err(|e| input_error(e.as_flag()))?;
    if args.trainer.is_some() && spec.method != Method::Irl {
        return Err(input_error(format!(
            "--trainer applies only to --method irl (this run is {})",
            spec.method
        )));
    }
    let external = args.advisor == "external";
    if external {
        if spec.method != Method::Irl {
            return Err(input_error(format!(
                "--advisor external applies only to --method irl (this run is {})",
                spec.method
            )));
        }
        if args.trainer.is_some() {
            return Err(input_error(
                "--trainer belongs to the built-in advisor; an external advisor has its own (irlab advisor --trainer FILE)",
            ));
        }
        if let Some(name) = advice::TEACHER_PARAMS
            .iter()
            .find(|name| args.params.get(name).is_some())
        {
            let flag = crate::params::flag(name);
            return Err(input_error(format!(
                "{flag} belongs to the built-in advisor; an external advisor has its own (irlab advisor {flag} …, or the person behind irlab human-proxy)"
            )));
        }
        if args.advice_timeout_ms == 0 {
            return Err(input_error("--advice-timeout-ms 0: must be at least 1"));
        }
    }
    let threads = args.threads.unwrap_or_else(default_threads);
    if threads == 0 {
        return Err(input_error("--threads 0: must be at least 1"));
    }
    if args.batch == 0 {
        return Err(input_error("--batch 0: must be at least 1"));
    }
    crate::limits::check_run(&crate::limits::RunSize {
        runs: args.runs,
        episodes: spec.episodes,
        max_steps: spec.max_steps,
        threads,
        batch: args.batch,
        per_run: args.per_run,
        external,
        advice_timeout_ms: args.advice_timeout_ms,
    })
    .map_err(|e| input_error(e.as_flags()))?;
    // Check, then act: nothing is written or removed until every check below has passed.
    let intent = if args.force {
        Intent::Force
    } else {
        Intent::New
    };
    let mut out = OutputDir::check(
        &args.out,
        intent,
        "use --force to overwrite, or another --out",
    )
    .map_err(input_error)?;

    let affordances = affordances_for(spec.method, args.affordances.as_deref())?;
    let trainer = match spec.method {
        Method::Irl if !external => {
            let choice = args
                .trainer
                .clone()
                .map_or(TrainerChoice::Default, TrainerChoice::File);
            Some(
                inputs::resolve_trainer(&choice, &affordances, spec.reading)
                    .map_err(input_error)?,
            )
        }
        _ => None,
    };
    let exp = spec
        .build(
            affordances.affordances,
            trainer.as_ref().map(|t| t.trainer.q()),
        )
        .map_err(|e| input_error(e.as_flag()))?;
    warn_dead_ends(&exp);
    // Tidied on every way out (a refusal, an error, a signal).
    let scope = external.then(|| Scope::enter(&args.out)).transpose()?;
    if let Some(scope) = &scope {
        advice::require_advisor(scope, args.wait_for_advisor)?;
    }
    if let Some(estimate) = crate::estimate::of(&[(&exp, args.runs)], threads) {
        eprintln!(
            "{}: a long experiment: {}",
            spec.method,
            estimate.describe()
        );
    }
    out.claim("irlab run").map_err(input_error)?;

    let counter = progress::Counter::default();
    let make_sink = || {
        progress::Counting::new(
            (
                Tallies::new(exp.episodes),
                args.per_run.then(RunRecords::default),
            ),
            &counter,
        )
    };
    let start = Instant::now();
    let episodes = args.runs.saturating_mul(exp.episodes as u64);
    let (parts, traffic) = progress::show_while(episodes, &counter, || match &scope {
        Some(scope) => {
            let timeout = Duration::from_millis(args.advice_timeout_ms);
            let settings = ExternalAdvice { timeout, point: 0 };
            advice::run_threads(
                scope,
                &exp,
                0..args.runs,
                threads,
                args.batch,
                &settings,
                args.wait_for_advisor,
                make_sink,
            )
            .map(|(parts, traffic)| (parts, Some(traffic)))
        }
        None => Ok((
            run_threads(&exp, 0..args.runs, threads, args.batch, make_sink),
            None,
        )),
    })?;
    drop(scope);
    let wall_seconds = start.elapsed().as_secs_f64();
    let mut tallies = Tallies::new(exp.episodes);
    let mut records = RunRecords::default();
    for (t, r) in parts.into_iter().map(|p| p.inner) {
        tallies.merge(&t);
        if let Some(r) = r {
            records.records.extend(r.records);
        }
    }
    let total = tallies.total();
    let env_steps = total.steps;

    results::write_experiment(
        &args.out,
        &tallies,
        spec.threshold_steps.unwrap_or(defaults::THRESHOLD_STEPS),
    )?;
    if args.per_run {
        output::write_csv(
            &args.out.join(output::names::RUNS),
            &results::RUN_COLUMNS,
            records.into_rows(),
            |cells, r| results::run_cells(cells, &r),
        )?;
    }
    let manifest = RunManifest {
        rerun: rerun_command(&args, &spec, external, threads),
        experiment: ExperimentParams {
            runs: args.runs,
            params: recorded_params(&spec, external),
        },
        affordances: affordances.provenance_noted(),
        trainer: trainer.map(|t| t.provenance),
        advice: (spec.method == Method::Irl).then(|| {
            advice_summary(
                &total,
                traffic.as_ref(),
                external.then_some(args.advice_timeout_ms),
            )
        }),
        execution: Execution {
            threads,
            batch: args.batch,
            env_steps,
            wall_seconds,
        },
        versions: Versions {
            irlab: env!("CARGO_PKG_VERSION").into(),
            trainer_format: TRAINER_VERSION,
        },
    };
    write_toml(&args.out.join(output::names::RUN_MANIFEST), &manifest)?;
    eprintln!(
        "{}: {} runs × {} episodes, {} env-steps in {:.3} s ({:.1} M steps/s); results in {}",
        spec.method,
        args.runs,
        spec.episodes,
        env_steps,
        wall_seconds,
        env_steps as f64 / wall_seconds.max(1e-9) / 1e6,
        args.out.display()
    );
    Ok(())
}

/// The affordances a method uses: `rl` none (it chooses from all actions), `aff` and `irl` the
/// ones named, learned by default.
pub fn affordances_for(method: Method, named: Option<&str>) -> anyhow::Result<ResolvedAffordances> {
    match (method, named) {
        (Method::Rl, Some(v)) => Err(input_error(format!(
            "--affordances {v}: applies only to --method aff and irl (rl chooses from all actions)"
        ))),
        (Method::Rl, None) => Ok(ResolvedAffordances::oracle()),
        (_, named) => {
            let choice = AffordanceChoice::parse(named.unwrap_or("learned"), Path::new(""));
            inputs::resolve_affordances(&choice).map_err(input_error)
        }
    }
}

/// Logs the states where the agent has no afforded action (episodes end there, truncated).
pub fn warn_dead_ends(exp: &Experiment) {
    let dead = exp.dead_ends();
    if !dead.is_empty() {
        tracing::warn!(
            states = ?dead,
            "the affordances allow no action in these states; episodes that reach one end as truncated"
        );
    }
}

/// The parameters that decided the results, resolved. An external advisor's consistency (and
/// the rest of `advice::TEACHER_PARAMS`) is its own, not the run's.
fn recorded_params(spec: &ExperimentSpec, external: bool) -> toml::Table {
    spec.entries()
        .into_iter()
        .filter(|(name, _)| !(external && advice::TEACHER_PARAMS.contains(name)))
        .map(|(name, value)| (name.to_string(), value))
        .collect()
}

fn rerun_command(args: &RunArgs, spec: &ExperimentSpec, external: bool, threads: usize) -> String {
    let mut cmd = format!("irlab run --runs {}", args.runs);
    for (name, value) in recorded_params(spec, external) {
        let text = match value {
            toml::Value::String(s) => s,
            other => other.to_string(),
        };
        cmd.push_str(&format!(" {} {text}", crate::params::flag(&name)));
    }
    if let Some(t) = &args.trainer {
        cmd.push_str(&format!(" --trainer {}", t.display()));
    }
    if let Some(a) = &args.affordances {
        cmd.push_str(&format!(" --affordances {a}"));
    }
    if external {
        cmd.push_str(&format!(
            " --advisor external --advice-timeout-ms {}",
            args.advice_timeout_ms
        ));
    }
    if args.per_run {
        cmd.push_str(" --per-run");
    }
    cmd.push_str(&format!(
        " --threads {threads} --out {}",
        args.out.display()
    ));
    cmd
}
