//! `irlab reproduce`: the paper's experiments end to end, under both readings of the paper
//! (SPEC.md §2b). It makes the inputs (learned affordances, each reading's default trainer),
//! runs each experiment as a sweep on the sweep server, reads the sweeps' files back, and
//! writes the figures and a report that sets both readings' numbers beside the paper's and
//! says, from the numbers, which reading is closer.
//!
//! ```text
//! DIR/READING/sweeps/NAME.toml   the sweep files (rerun with `irlab sweep`), READING = authors, text
//! DIR/READING/data/NAME/         their outputs: episodes.csv, points.csv, sweep.toml, manifest.toml
//! DIR/fig10.svg … fig17.svg      the figures of the reading closer to the paper
//! DIR/OTHER/fig10.svg …          the other reading's figures
//! DIR/report.md, report.html (figures inline), report.json (every number)
//! ```

pub mod compare;

pub mod data;
pub mod experiments;
pub mod figures;
pub mod findings;
pub mod report;

use crate::affordances::Affordances;
use crate::engine::parallel::DEFAULT_BATCH;
use crate::error::input_error;
use crate::inputs::{self, AffordanceChoice, ResolvedAffordances, ResolvedTrainer, TrainerChoice};
use crate::ipc::MAX_WORKERS;
use crate::output;
use crate::params::{Reading, check_runs};
use crate::sweep::coordinator::{self, MANIFEST, SweepOptions};
use anyhow::{Context, ensure};
use experiments::{Length, PaperExperiment, SEED, paper_experiments};
use irlab_schemas::manifest::Provenance;
use report::{ExperimentRecord, InputRecord, MaskCheck, ReadingReport, Report, Timings};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The readings run, in the order the report shows them.
pub const READINGS: [Reading; 2] = [Reading::Authors, Reading::Text];
pub const SWEEPS_DIR: &str = "sweeps";
pub const DATA_DIR: &str = "data";
pub const REPORT_MD: &str = "report.md";
pub const REPORT_HTML: &str = "report.html";
pub const REPORT_JSON: &str = "report.json";
/// The figures, one per figure of the paper.
pub const FIGURES: [&str; 8] = [
    "fig10", "fig11", "fig12", "fig13", "fig14", "fig15", "fig16", "fig17",
];
/// Fewest episodes a shortened experiment may have: the report's early windows are 10 long.
pub const MIN_EPISODES: u32 = 10;

/// What `irlab reproduce` was asked to do.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub out: PathBuf,
    pub runs: u64,
    pub workers: usize,
    pub force: bool,
    pub length: Length,
    /// The command line that reruns this reproduction, for the report.
    pub command: String,
}

/// What a finished reproduction wrote.
#[derive(Debug, Clone)]
pub struct ReproduceSummary {
    pub report: PathBuf,
    pub timings: Timings,
    /// Both readings' scores, and which is closer to the paper.
    pub comparison: compare::Comparison,
}

/// Every entry `reproduce` writes into its output directory (what `--force` replaces).
fn own_entries() -> Vec<String> {
    let mut names: Vec<String> = [REPORT_MD, REPORT_HTML, REPORT_JSON]
        .map(String::from)
        .to_vec();
    names.extend(READINGS.iter().map(|r| r.name().to_string()));
    names.extend(FIGURES.iter().map(|f| format!("{f}.svg")));
    names
}

/// Checks every option before any work starts.
fn check(opts: &ReproduceOptions) -> anyhow::Result<()> {
    check_runs(opts.runs).map_err(|e| input_error(e.as_flag()))?;
    if opts.workers == 0 || opts.workers > MAX_WORKERS {
        return Err(input_error(format!(
            "--workers {}: must be between 1 and {MAX_WORKERS}",
            opts.workers
        )));
    }
    for (flag, episodes) in [
        ("--baseline-episodes", opts.length.baseline_episodes),
        ("--irl-episodes", opts.length.irl_episodes),
    ] {
        if episodes < MIN_EPISODES {
            return Err(input_error(format!(
                "{flag} {episodes}: must be at least {MIN_EPISODES}"
            )));
        }
    }
    Ok(())
}

/// Refuses a non-empty output directory unless forced; forced, removes what an earlier
/// reproduction wrote there (and nothing else).
fn prepare_out(dir: &Path, force: bool) -> anyhow::Result<()> {
    output::prepare_dir(dir, force).map_err(input_error)?;
    for name in own_entries() {
        let path = dir.join(&name);
        if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else if path.exists() {
            std::fs::remove_file(&path)
        } else {
            continue;
        }
        .with_context(|| format!("removing {}", path.display()))?;
    }
    for reading in READINGS {
        for sub in [SWEEPS_DIR, DATA_DIR] {
            let path = dir.join(reading.name()).join(sub);
            std::fs::create_dir_all(&path)
                .with_context(|| format!("creating {}", path.display()))?;
        }
    }
    Ok(())
}

fn record(provenance: &Provenance, seconds: f64) -> InputRecord {
    InputRecord {
        source: provenance.source.clone(),
        checksum: provenance.checksum.clone(),
        detail: provenance.detail.clone(),
        seconds,
    }
}

/// Where the learned masks and the task's rules disagree.
fn mask_check(affordances: &Affordances) -> MaskCheck {
    let (afforded_but_failing, forbidden_but_working) = affordances.disagreement_with_task();
    MaskCheck {
        afforded_but_failing,
        forbidden_but_working,
        pairs: crate::task::PAIRS as u32,
    }
}

/// Refuses a sweep whose manifest records other inputs than the ones this report names:
/// the report's checksums must be those of what the sweeps used.
fn check_sweep_inputs(
    dir: &Path,
    affordances: &ResolvedAffordances,
    trainer: &ResolvedTrainer,
    uses_trainer: bool,
) -> anyhow::Result<()> {
    let path = dir.join(MANIFEST);
    let manifest: toml::Table = std::fs::read_to_string(&path)
        .with_context(|| format!("reading {}", path.display()))?
        .parse()
        .with_context(|| format!("parsing {}", path.display()))?;
    let checksums = |key: &str| -> Vec<String> {
        manifest
            .get(key)
            .and_then(|v| v.as_array())
            .map(|list| {
                list.iter()
                    .filter_map(|p| p.get("checksum")?.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    let expected = |p: &Provenance| p.checksum.clone().into_iter().collect::<Vec<_>>();
    ensure!(
        checksums("affordances") == expected(&affordances.provenance),
        "{}: the sweep used affordances {:?}, not the model {:?} this report describes",
        path.display(),
        checksums("affordances"),
        affordances.provenance.checksum
    );
    if uses_trainer {
        ensure!(
            checksums("trainers") == expected(&trainer.provenance),
            "{}: the sweep used trainers {:?}, not the trainer {:?} this report describes",
            path.display(),
            checksums("trainers"),
            trainer.provenance.checksum
        );
    }
    Ok(())
}

/// Runs one experiment as a sweep: writes its sweep file, runs it into its data directory.
fn run_sweep(
    opts: &ReproduceOptions,
    exp: &PaperExperiment,
    reading: Reading,
) -> anyhow::Result<(ExperimentRecord, f64)> {
    let base = opts.out.join(reading.name());
    let file = base.join(SWEEPS_DIR).join(format!("{}.toml", exp.name));
    let data = base.join(DATA_DIR).join(exp.name);
    output::write_atomic(&file, exp.sweep_toml(opts.runs, reading).as_bytes())
        .with_context(|| format!("writing {}", file.display()))?;
    eprintln!(
        "reproduce: {} reading, sweep {} ({} curves, {} runs × {} episodes)",
        reading,
        exp.name,
        exp.curves.len(),
        opts.runs,
        exp.episodes
    );
    let start = Instant::now();
    let summary = coordinator::run(&SweepOptions {
        file: file.clone(),
        out: data.clone(),
        workers: opts.workers,
        resume: false,
        force: false,
        job_runs: None,
        batch: DEFAULT_BATCH,
        worker_exe: None,
        wait_for_advisor: false,
        stall_timeout: coordinator::STALL_TIMEOUT,
    })
    .with_context(|| format!("sweep {}", exp.name))?;
    let seconds = start.elapsed().as_secs_f64();
    eprintln!(
        "reproduce: sweep {} done: {} env-steps in {:.2} s",
        exp.name, summary.env_steps, seconds
    );
    let relative = |p: &Path| p.strip_prefix(&opts.out).unwrap_or(p).display().to_string();
    Ok((
        ExperimentRecord {
            name: exp.name.into(),
            description: exp.description.into(),
            sweep_file: relative(&file),
            data_dir: relative(&data),
            curves: exp.curves.iter().map(|c| c.label.clone()).collect(),
            runs: opts.runs,
            episodes: exp.episodes,
            env_steps: summary.env_steps,
            seconds,
            rerun: format!(
                "irlab sweep {} --out {} --workers {}",
                file.display(),
                data.display(),
                opts.workers
            ),
        },
        seconds,
    ))
}

/// Runs the whole reproduction.
pub fn run(opts: &ReproduceOptions) -> anyhow::Result<ReproduceSummary> {
    let start = Instant::now();
    check(opts)?;
    prepare_out(&opts.out, opts.force)?;

    // Made here, before the sweeps, so that their cost is measured apart from the sweeps'
    // (which then find the model in the cache and retrain the same deterministic trainer).
    let clock = Instant::now();
    let affordances = inputs::resolve_affordances(&AffordanceChoice::Learned)
        .context("making the learned affordance model")?;
    let affordance_seconds = clock.elapsed().as_secs_f64();
    eprintln!(
        "reproduce: affordance model {} ({}) in {:.2} s",
        affordances.provenance.checksum.as_deref().unwrap_or("-"),
        affordances.provenance.detail.as_deref().unwrap_or(""),
        affordance_seconds
    );
    // Each reading: its trainer, its sweeps, its findings.
    struct Done {
        reading: Reading,
        trainer: ResolvedTrainer,
        trainer_seconds: f64,
        records: Vec<ExperimentRecord>,
        data: Vec<data::ExperimentData>,
        findings: findings::Findings,
    }
    let experiments = paper_experiments(opts.length);
    let mut done = Vec::new();
    let mut sweep_seconds = 0.0;
    let mut figure_seconds = 0.0;
    for reading in READINGS {
        let clock = Instant::now();
        let trainer = inputs::resolve_trainer(&TrainerChoice::Default, &affordances, reading)
            .with_context(|| format!("training the default trainer ({reading} reading)"))?;
        let trainer_seconds = clock.elapsed().as_secs_f64();
        eprintln!(
            "reproduce: {reading} reading, trainer {} ({}) in {:.3} s",
            trainer.provenance.checksum.as_deref().unwrap_or("-"),
            trainer.provenance.detail.as_deref().unwrap_or(""),
            trainer_seconds
        );
        let mut records = Vec::new();
        for exp in &experiments {
            let (record, seconds) = run_sweep(opts, exp, reading)?;
            let uses_trainer = exp
                .curves
                .iter()
                .any(|c| c.method == crate::engine::Method::Irl);
            check_sweep_inputs(
                &opts.out.join(reading.name()).join(DATA_DIR).join(exp.name),
                &affordances,
                &trainer,
                uses_trainer,
            )?;
            sweep_seconds += seconds;
            records.push(record);
        }
        let clock = Instant::now();
        let data = findings::load_all(&opts.out.join(reading.name()).join(DATA_DIR))?;
        let findings = findings::findings(&data);
        figure_seconds += clock.elapsed().as_secs_f64();
        done.push(Done {
            reading,
            trainer,
            trainer_seconds,
            records,
            data,
            findings,
        });
    }
    let comparison = compare::compare(
        &done
            .iter()
            .map(|d| (d.reading, &d.findings))
            .collect::<Vec<_>>(),
    );

    // The closer reading's figures in DIR, the other's in DIR/READING.
    let clock = Instant::now();
    let mut svgs = Vec::new();
    for d in &done {
        let closer = d.reading.name() == comparison.closer;
        let dir = if closer {
            opts.out.clone()
        } else {
            opts.out.join(d.reading.name())
        };
        for figure in figures::paper_figures(&d.data) {
            let svg = figure.to_svg()?;
            let path = dir.join(format!("{}.svg", figure.id));
            output::write_atomic(&path, svg.as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
            if closer {
                svgs.push((figure.id, svg));
            }
        }
    }
    figure_seconds += clock.elapsed().as_secs_f64();
    eprintln!(
        "reproduce: {} figures in {:.3} s",
        FIGURES.len() * done.len(),
        figure_seconds
    );

    let timings = Timings {
        affordances: affordance_seconds,
        trainer: done.iter().map(|d| d.trainer_seconds).sum(),
        sweeps: sweep_seconds,
        figures: figure_seconds,
        total: start.elapsed().as_secs_f64(),
    };
    let readings: Vec<ReadingReport> = done
        .into_iter()
        .map(|d| ReadingReport {
            reading: d.reading.name().into(),
            dir: format!("{}/", d.reading.name()),
            figures_dir: if d.reading.name() == comparison.closer {
                String::new()
            } else {
                format!("{}/", d.reading.name())
            },
            trainer: record(&d.trainer.provenance, d.trainer_seconds),
            experiments: d.records,
            findings: d.findings,
        })
        .collect();
    let report = Report {
        irlab_version: env!("CARGO_PKG_VERSION").into(),
        command: opts.command.clone(),
        runs: opts.runs,
        seed: SEED,
        workers: opts.workers,
        paper_length: opts.length.is_paper(),
        affordances: record(&affordances.provenance, affordance_seconds),
        masks: mask_check(&affordances.affordances),
        readings,
        comparison,
        timings: timings.clone(),
    };
    let json = serde_json::to_string_pretty(&report).context("encoding report.json")?;
    let writes = [
        (REPORT_JSON, json),
        (REPORT_MD, report::markdown(&report)),
        (
            REPORT_HTML,
            report::html(&report, |id| {
                svgs.iter()
                    .find(|(f, _)| *f == id)
                    .map(|(_, s)| s.clone())
                    .unwrap_or_default()
            }),
        ),
    ];
    for (name, text) in writes {
        let path = opts.out.join(name);
        output::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ReproduceSummary {
        report: opts.out.join(REPORT_MD),
        timings,
        comparison: report.comparison.clone(),
    })
}
