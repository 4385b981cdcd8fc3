//! `irlab bench`: engine throughput, implementations side by side in one run.

use crate::bench::{self, Implementation};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Which workload: rl, aff, irl or all.
    #[arg(long, default_value = "all", value_parser = ["rl", "aff", "irl", "all"])]
    pub workload: String,
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed repetitions of each implementation; the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Divide the standard runs by this (a quick look, not a benchmark).
    #[arg(long, default_value_t = 1, hide = true)]
    pub scale: u64,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let names: Vec<&'static str> = match args.workload.as_str() {
        "all" => vec!["rl", "aff", "irl"],
        "rl" => vec!["rl"],
        "aff" => vec!["aff"],
        _ => vec!["irl"],
    };
    if args.repeat == 0 {
        return Err(super::input_error("--repeat 0: must be at least 1"));
    }
    let workloads = bench::standard_workloads(&names, args.scale)?;
    if !args.json {
        println!(
            "{:<8} {:<10} {:>7} {:>12} {:>10} {:>10}   (median of {}, min–max s)",
            "workload", "impl", "threads", "env-steps", "seconds", "Msteps/s", args.repeat
        );
    }
    for w in &workloads {
        let results = bench::measure(
            w,
            &[Implementation::Reference, Implementation::Batch],
            args.repeat,
        );
        for m in &results {
            if args.json {
                println!("{}", serde_json::to_string(m)?);
            } else {
                println!(
                    "{:<8} {:<10} {:>7} {:>12} {:>10.4} {:>10.1}   ({:.4}–{:.4})",
                    m.workload,
                    m.implementation,
                    m.threads,
                    m.steps,
                    m.seconds,
                    m.msteps_per_s,
                    m.min_seconds,
                    m.max_seconds
                );
            }
        }
        if !args.json {
            println!(
                "{:<8} soa / reference: {:.2}×",
                w.name,
                results[1].msteps_per_s / results[0].msteps_per_s
            );
        }
    }
    Ok(())
}
