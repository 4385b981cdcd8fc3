//! The sweep server's processes started from Python (`python -m irlab._cli sweep|worker …`):
//! the coordinator of `irlab sweep` and its workers, run by the same library code as the
//! `irlab` executable, with the interpreter as the program that workers are started with. They
//! run in processes of their own, so that iceoryx2 and its signal handlers stay out of the
//! user's interpreter. Also sweep plans given as dicts, checked and written as sweep files.

use crate::convert;
use clap::Parser;
use irlab::cli::sweep::{SweepArgs, WorkerArgs};
use irlab::sweep::coordinator::{self, SweepOptions, WorkerCommand};
use irlab::sweep::plan;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "irlab", version)]
enum Entry {
    /// Run a parameter sweep on worker processes over shared memory.
    Sweep(SweepArgs),
    /// Work for a running sweep.
    Worker(WorkerArgs),
}

/// `irlab sweep` with workers started as `PYTHON -m irlab._cli worker --attach DIR`.
fn sweep(args: SweepArgs, python: PathBuf) -> anyhow::Result<()> {
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if !(args.stall_timeout_s.is_finite() && args.stall_timeout_s > 0.0) {
        return Err(irlab::cli::input_error(format!(
            "--stall-timeout-s {}: must be a positive number of seconds",
            args.stall_timeout_s
        )));
    }
    let summary = coordinator::run(&SweepOptions {
        file: args.file.clone(),
        out: args.out.clone(),
        workers,
        resume: args.resume,
        force: args.force,
        job_runs: args.job_runs,
        batch: args.batch,
        worker_exe: Some(WorkerCommand {
            program: python,
            args: vec!["-m".into(), "irlab._cli".into()],
        }),
        wait_for_advisor: args.wait_for_advisor,
        stall_timeout: std::time::Duration::from_secs_f64(args.stall_timeout_s),
    })?;
    eprintln!(
        "sweep {}: {} points, {} runs, {} env-steps in {:.2} s ({workers} workers); results in {}",
        args.file.display(),
        summary.points,
        summary.runs,
        summary.env_steps,
        summary.wall_seconds,
        args.out.display()
    );
    Ok(())
}

/// `cli_main(argv, python)`: runs `irlab sweep …` or `irlab worker …` in this process and
/// returns its exit code (0, 1, 2 for bad input, 130 when interrupted), as the executable does.
#[pyfunction]
fn cli_main(py: Python<'_>, argv: Vec<String>, python: PathBuf) -> i32 {
    py.detach(|| {
        let entry = match Entry::try_parse_from(std::iter::once("irlab".to_string()).chain(argv)) {
            Ok(entry) => entry,
            Err(err) if !err.use_stderr() => {
                let _ = err.print();
                return 0;
            }
            Err(err) => {
                let rendered = err.render().to_string();
                let message: Vec<&str> = rendered
                    .lines()
                    .take_while(|l| !l.trim().is_empty())
                    .map(str::trim)
                    .collect();
                eprintln!("irlab: {}", message.join(" ").trim_start_matches("error: "));
                return 2;
            }
        };
        let result = irlab::engine::kernel::Kernel::requested()
            .map_err(irlab::cli::input_error)
            .and_then(|_| irlab::cli::init_logging())
            .and_then(|()| match entry {
                Entry::Sweep(args) => sweep(args, python),
                Entry::Worker(args) => irlab::cli::sweep::worker(args),
            });
        match result {
            Ok(()) => 0,
            Err(err) => {
                eprintln!("irlab: {}", irlab::error::one_line(&err));
                irlab::cli::exit_code(&err) as i32
            }
        }
    })
}

/// `plan_toml(plan, base_dir)`: a sweep plan given as a dict, as the text of a sweep file that
/// reads the same from any directory (paths made absolute against `base_dir`), checked as
/// `irlab sweep` checks a file: a mistake is a ValueError with the line and column in that
/// text.
#[pyfunction]
fn plan_toml(plan: &Bound<'_, PyAny>, base_dir: PathBuf) -> PyResult<String> {
    let toml::Value::Table(mut table) = convert::to_toml("plan", plan)? else {
        return Err(PyValueError::new_err(
            "plan: give a dict of the shape of a sweep file",
        ));
    };
    plan::absolute_paths(&mut table, &base_dir);
    let text = toml::to_string(&table).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    plan::parse(&text, "plan", &base_dir)
        .map_err(|e| PyValueError::new_err(format!("{e}\n(the plan as a sweep file:)\n{text}")))?;
    Ok(text)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add_function(wrap_pyfunction!(plan_toml, m)?)
}
