//! `irlab study`: studies that the field runs, each a sweep on the sweep server, its figures and
//! a report computed from the sweep's files.
//!
//! - `budgets` (`budgets`): every teaching strategy at every advice budget — when should a
//!   limited budget be spent, who should start the exchange, what attention does it cost?
//! - `exploration` (`exploration`): the paper's future work — does a stronger base learner
//!   (softmax, VDBE) need fewer advised actions, and how does advice compare with critique?
//!
//! ```text
//! DIR/NAME.toml          the sweep file (rerun with `irlab sweep`)
//! DIR/data/              the sweep's output: episodes.csv, summary.csv, points.csv, …
//! DIR/*.svg              the figures
//! DIR/report.md, report.html (figures inline)
//! ```

pub mod budgets;
pub mod exploration;

use crate::engine::parallel::DEFAULT_BATCH;
use crate::error::input_error;
use crate::ipc::MAX_WORKERS;
use crate::output;
use crate::params::{Reading, check_runs};
use crate::reproduce::data::read_by_point;
use crate::reproduce::figures::Figure;
use crate::reproduce::report::{self, Block};
use crate::sweep::coordinator::{self, SweepOptions};
use anyhow::Context;
use irlab_schemas::rows::{EpisodeRow, SummaryRow};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

pub const DATA_DIR: &str = "data";
pub const REPORT_MD: &str = "report.md";
pub const REPORT_HTML: &str = "report.html";

/// What a study was asked to do.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    pub out: PathBuf,
    pub runs: u64,
    pub workers: usize,
    pub reading: Reading,
    pub force: bool,
    /// The command line that reruns the study, for the report.
    pub command: String,
}

/// What a finished study wrote.
#[derive(Debug, Clone)]
pub struct StudySummary {
    pub report: PathBuf,
    pub points: usize,
    pub env_steps: u64,
    pub seconds: f64,
    /// The report's findings, one line each.
    pub findings: Vec<String>,
}

/// A sweep's results read back from its files.
pub struct SweepData {
    pub episodes: BTreeMap<u32, Vec<EpisodeRow>>,
    pub summary: BTreeMap<u32, SummaryRow>,
    pub env_steps: u64,
}

impl SweepData {
    pub fn rows(&self, point: u32) -> &[EpisodeRow] {
        &self.episodes[&point]
    }

    pub fn summary(&self, point: u32) -> &SummaryRow {
        &self.summary[&point]
    }
}

/// Checks the options and prepares the output directory, refusing a non-empty one unless
/// forced (then only what a study writes is replaced). `names` are the study's own files.
fn prepare(opts: &StudyOptions, names: &[&str]) -> anyhow::Result<()> {
    check_runs(opts.runs).map_err(|e| input_error(e.as_flag()))?;
    if opts.workers == 0 || opts.workers > MAX_WORKERS {
        return Err(input_error(format!(
            "--workers {}: must be between 1 and {MAX_WORKERS}",
            opts.workers
        )));
    }
    output::prepare_dir(&opts.out, opts.force).map_err(input_error)?;
    for name in names.iter().chain([&DATA_DIR, &REPORT_MD, &REPORT_HTML]) {
        let path = opts.out.join(name);
        if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else if path.exists() {
            std::fs::remove_file(&path)
        } else {
            continue;
        }
        .with_context(|| format!("removing {}", path.display()))?;
    }
    Ok(())
}

/// Writes the sweep file and runs it on the sweep server into `DIR/data`.
fn run_sweep(opts: &StudyOptions, name: &str, text: &str) -> anyhow::Result<SweepData> {
    let file = opts.out.join(format!("{name}.toml"));
    output::write_atomic(&file, text.as_bytes())
        .with_context(|| format!("writing {}", file.display()))?;
    let data = opts.out.join(DATA_DIR);
    let summary = coordinator::run(&SweepOptions {
        file,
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
    .with_context(|| format!("sweep {name}"))?;
    let episodes = read_by_point(&data.join(crate::results::EPISODES_CSV))?;
    let summary_rows: BTreeMap<u32, Vec<SummaryRow>> =
        read_by_point(&data.join(crate::results::SUMMARY_CSV))?;
    Ok(SweepData {
        episodes,
        summary: summary_rows
            .into_iter()
            .filter_map(|(point, mut rows)| Some((point, rows.pop()?)))
            .collect(),
        env_steps: summary.env_steps,
    })
}

/// Writes the figures and the report (Markdown and HTML with the figures inline).
fn write_report(
    opts: &StudyOptions,
    title: &str,
    figures: &[Figure],
    blocks: impl Fn() -> Vec<Block>,
) -> anyhow::Result<PathBuf> {
    let mut svgs = Vec::new();
    for figure in figures {
        let svg = figure.to_svg()?;
        let path = opts.out.join(format!("{}.svg", figure.id));
        output::write_atomic(&path, svg.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        svgs.push((figure.id, svg));
    }
    let md = opts.out.join(REPORT_MD);
    output::write_atomic(&md, report::markdown_of(blocks()).as_bytes())
        .with_context(|| format!("writing {}", md.display()))?;
    let html = opts.out.join(REPORT_HTML);
    let page = report::html_of(title, blocks(), |id| {
        svgs.iter()
            .find(|(f, _)| *f == id)
            .map(|(_, s)| s.clone())
            .unwrap_or_default()
    });
    output::write_atomic(&html, page.as_bytes())
        .with_context(|| format!("writing {}", html.display()))?;
    Ok(md)
}

/// A mean with its 95 % half-width as the report prints it.
fn with_ci(mean: f64, ci: Option<f64>) -> String {
    match ci {
        Some(h) => format!("{mean:.2} ± {h:.2}"),
        None => format!("{mean:.2}"),
    }
}

/// Whether `a` is above `b` with disjoint 95 % intervals.
fn clearly_above(a: &SummaryRow, b: &SummaryRow) -> bool {
    a.auc_reward - a.auc_reward_ci95.unwrap_or(0.0)
        > b.auc_reward + b.auc_reward_ci95.unwrap_or(0.0)
}

/// What makes one study: its name (of the sweep file too), its figures, its sweep file and how
/// its results are read.
struct Study {
    name: &'static str,
    figures: &'static [&'static str],
    sweep_toml: fn(&StudyOptions) -> String,
    figures_of: fn(&SweepData, u64) -> Vec<Figure>,
    findings: fn(&SweepData) -> Vec<String>,
    blocks: fn(&StudyOptions, &SweepData, &[String], f64) -> Vec<Block>,
}

/// Runs a study: checks the output directory, runs the sweep (timed), writes the figures and
/// the report.
fn run_study(opts: &StudyOptions, study: &Study) -> anyhow::Result<StudySummary> {
    let names: Vec<String> = study
        .figures
        .iter()
        .map(|f| format!("{f}.svg"))
        .chain([format!("{}.toml", study.name)])
        .collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    prepare(opts, &names)?;
    let start = Instant::now();
    let data = run_sweep(opts, study.name, &(study.sweep_toml)(opts))?;
    let seconds = start.elapsed().as_secs_f64();
    let figures = (study.figures_of)(&data, opts.runs);
    let findings = (study.findings)(&data);
    let title = format!("irlab study {}", study.name);
    let report = write_report(opts, &title, &figures, || {
        (study.blocks)(opts, &data, &findings, seconds)
    })?;
    Ok(StudySummary {
        report,
        points: data.summary.len(),
        env_steps: data.env_steps,
        seconds,
        findings,
    })
}
