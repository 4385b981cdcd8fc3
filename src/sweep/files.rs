//! The one writer of a sweep's files, used by the coordinator and by `irlab merge`: the plan
//! (`sweep.toml`, `points.csv`), the results (`episodes.csv`, `summary.csv`, `evals.csv`), the
//! record of how they were computed (`execution.toml`) and, last, `manifest.toml`.
//!
//! Everything but `execution.toml` is a pure function of the plan, its inputs and the tallies,
//! so a sweep run on one machine and the same sweep merged from shards give the same bytes:
//! `manifest.toml` says what the results are (plan, inputs, totals, versions), `execution.toml`
//! how they were had this time (workers, job sizes, times, the command to rerun).

use super::aggregate::Results;
use super::inputs::Inputs;
use super::plan::{self, SweepPlan};
use crate::engine::external::AdviceTraffic;
use crate::output::{self, names, write_csv};
use crate::results::{SweepEpisodes, SweepPoints};
use anyhow::Context;
use irlab_schemas::manifest::{AdviceSummary, Provenance, Versions};
use serde::Serialize;
use std::path::Path;

/// `manifest.toml` of a sweep.
#[derive(Debug, Serialize)]
struct Manifest<'a> {
    name: &'a str,
    plan_hash: String,
    seed: u64,
    runs_per_point: u64,
    points: usize,
    runs: u64,
    env_steps: u64,
    trainers: Vec<Provenance>,
    affordances: Vec<Provenance>,
    #[serde(skip_serializing_if = "Option::is_none")]
    advice: Option<AdviceSummary>,
    versions: Versions,
}

/// Writes `sweep.toml` (the resolved plan) and `points.csv` (each point's parameters).
pub fn write_plan(dir: &Path, plan: &SweepPlan) -> anyhow::Result<()> {
    let path = dir.join(names::RESOLVED);
    output::write_atomic(&path, plan.resolved_toml().as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let Some(first) = plan.points.first() else {
        return Ok(());
    };
    let mut header = vec!["point"];
    header.extend(first.columns().iter().map(|(k, _)| *k));
    write_csv(
        &dir.join(names::POINTS),
        &header,
        &plan.points,
        |cells, p| {
            cells.int(p.id);
            for (_, v) in p.columns() {
                cells.text(&v);
            }
        },
    )?;
    Ok(())
}

/// Writes the result files, then `execution` as `execution.toml`, then `manifest.toml`, last
/// (its presence says the sweep is complete). `traffic` is the external advice, if the sweep
/// had external advisors; `episodes` is `episodes.csv` when it was written while the sweep ran.
#[allow(clippy::too_many_arguments)]
pub fn write_results(
    dir: &Path,
    plan: &SweepPlan,
    plan_hash: u64,
    inputs: &Inputs,
    results: &Results,
    traffic: Option<&AdviceTraffic>,
    execution: &impl Serialize,
    episodes: Option<SweepEpisodes>,
) -> anyhow::Result<()> {
    let points = match episodes {
        Some(streamed) => SweepPoints::Streamed(streamed),
        None => SweepPoints::Tallies(results.points(plan)),
    };
    let total = crate::results::write_sweep(dir, points)?;
    output::write_toml(&dir.join(names::EXECUTION), execution)?;
    let (trainers, affordances) = inputs.provenance();
    let manifest = Manifest {
        name: &plan.name,
        plan_hash: format!("{plan_hash:016x}"),
        seed: plan.seed,
        runs_per_point: plan.runs,
        points: plan.points.len(),
        runs: plan.runs * plan.points.len() as u64,
        env_steps: total.steps,
        trainers,
        affordances,
        advice: plan.points.iter().any(|p| p.advisor.is_some()).then(|| {
            crate::results::advice_summary(
                &total,
                traffic,
                plan.points.iter().find_map(|p| match p.advisor {
                    Some(plan::Advisor::External { timeout_ms }) => Some(timeout_ms),
                    _ => None,
                }),
            )
        }),
        versions: Versions {
            irlab: env!("CARGO_PKG_VERSION").into(),
            trainer_format: irlab_schemas::files::TRAINER_VERSION,
        },
    };
    output::write_toml(&dir.join(names::MANIFEST), &manifest)
}
