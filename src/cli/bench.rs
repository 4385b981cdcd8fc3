//! `irlab bench`: throughput, implementations side by side in one run (see `crate::bench`).

use crate::bench::{self, Measurement};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// rl, aff, irl (kernels against the reference), sweep (1 and 2 worker processes against
    /// the engine alone), advice (an attached advisor against the built-in one), strategies
    /// and explorations (every teaching strategy, every exploration rule the kernels step, in
    /// the fastest kernel), scaling (cost against runs, episodes and batch size), or all
    /// (every one but scaling).
    #[arg(long, default_value = "all", value_parser = ["rl", "aff", "irl", "sweep", "advice", "strategies", "explorations", "scaling", "all"])]
    pub workload: String,
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed repetitions of each implementation; the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Points of the sweep workload (each --sweep-runs runs × 1000 episodes of aff; 250 points
    /// of 100 runs are about 2 s of engine work on one core).
    #[arg(long, default_value_t = 250)]
    pub sweep_points: usize,
    /// Runs of every point of the sweep workload.
    #[arg(long, default_value_t = 100)]
    pub sweep_runs: u64,
    /// Environments the apprentice of the advice workload steps in lockstep (at most one
    /// question out each).
    #[arg(long, default_value_t = crate::bench::ADVICE_BATCH)]
    pub advice_batch: usize,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.repeat == 0 {
        return Err(super::input_error("--repeat 0: must be at least 1"));
    }
    let most = crate::limits::MAX_POINTS;
    if args.sweep_points == 0 || args.sweep_points as u64 > most {
        return Err(super::input_error(format!(
            "--sweep-points {}: must be between 1 and {most}, the points a sweep may have",
            args.sweep_points
        )));
    }
    // A benchmark, not a study: at most a million runs per point.
    const MOST_RUNS: u64 = 1_000_000;
    if args.sweep_runs == 0 || args.sweep_runs > MOST_RUNS {
        return Err(super::input_error(format!(
            "--sweep-runs {}: must be between 1 and {MOST_RUNS}",
            args.sweep_runs
        )));
    }
    if args.advice_batch == 0 || args.advice_batch > crate::bench::MAX_ADVICE_BATCH {
        return Err(super::input_error(format!(
            "--advice-batch {}: must be between 1 and {}",
            args.advice_batch,
            crate::bench::MAX_ADVICE_BATCH
        )));
    }
    let w = args.workload.as_str();
    let wants = |name: &str| w == name || (w == "all" && name != "scaling");
    let engines: Vec<&'static str> = ["rl", "aff", "irl"]
        .into_iter()
        .filter(|n| wants(n))
        .collect();
    let mut measured: Vec<Measurement> = Vec::new();
    let mut show = |batch: Vec<Measurement>, json: bool| -> anyhow::Result<()> {
        for m in &batch {
            if json {
                println!("{}", serde_json::to_string(m)?);
            } else {
                let who = match (m.threads, m.workers) {
                    (_, Some(w)) => format!("{w} workers"),
                    (Some(t), _) => format!("{t} thread"),
                    _ => String::new(),
                };
                let extra: Vec<String> = m
                    .extra
                    .iter()
                    .map(|(k, v)| match v.as_f64() {
                        Some(f) if !v.is_i64() && !v.is_u64() => format!("{k} {f:.3}"),
                        _ => format!("{k} {v}"),
                    })
                    .collect();
                println!(
                    "{:<8} {:<28} {:<10} {:>11} steps {:>8.4} s {:>8.1} M/s  (min {:.4}, max {:.4}, n {})  {}",
                    m.workload,
                    m.implementation,
                    who,
                    m.steps,
                    m.seconds,
                    m.msteps_per_s,
                    m.min_seconds,
                    m.max_seconds,
                    m.repetitions,
                    extra.join(", ")
                );
            }
        }
        measured.extend(batch);
        Ok(())
    };
    if !engines.is_empty() {
        show(bench::engines(&engines, args.repeat)?, args.json)?;
    }
    if wants("sweep") {
        show(
            bench::sweep(args.sweep_points, args.sweep_runs, args.repeat)?,
            args.json,
        )?;
    }
    if wants("advice") {
        show(
            bench::advice_costs(args.repeat, args.advice_batch)?,
            args.json,
        )?;
        show(bench::advice(args.repeat, args.advice_batch)?, args.json)?;
    }
    if wants("strategies") {
        show(bench::strategies(args.repeat)?, args.json)?;
    }
    if wants("explorations") {
        show(bench::explorations(args.repeat)?, args.json)?;
    }
    if wants("scaling") {
        show(bench::scaling(args.repeat)?, args.json)?;
    }
    let memory = bench::memory_per_environment();
    if args.json {
        println!("{memory}");
    } else {
        println!("memory   {memory}");
        for name in &engines {
            let rate = |imp: &str| {
                measured
                    .iter()
                    .find(|m| m.workload == *name && m.implementation == imp)
                    .map(|m| m.msteps_per_s)
            };
            let Some(reference) = rate("reference") else {
                continue;
            };
            for m in measured
                .iter()
                .filter(|m| m.workload == *name && m.implementation != "reference")
            {
                println!(
                    "{name:<8} {} / reference: {:.2}×",
                    m.implementation,
                    m.msteps_per_s / reference
                );
            }
        }
    }
    Ok(())
}
