//! `irlab-worker --attach DIR`: the sweep worker as an executable of its own, for launchers that
//! start workers themselves (a batch scheduler, a service manager). It runs the same loop as
//! `irlab worker --attach DIR`: ask the sweep's coordinator for jobs, step them, send results.

use clap::Parser;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "irlab-worker",
    version,
    about = "Work for a running irlab sweep"
)]
struct Args {
    #[command(flatten)]
    worker: irlab::cli::sweep::WorkerArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let checked = irlab::engine::kernel::Kernel::requested().map_err(irlab::cli::input_error);
    match checked
        .and_then(|_| irlab::cli::init_logging())
        .and_then(|()| irlab::cli::sweep::worker(args.worker))
    {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("irlab-worker: {}", irlab::error::one_line(&err));
            ExitCode::from(irlab::error::exit_code(&err))
        }
    }
}
