use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match irlab::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) if !err.use_stderr() => {
            // --help and --version
            let _ = err.print();
            return ExitCode::SUCCESS;
        }
        Err(err) => {
            let rendered = err.render().to_string();
            let first = rendered.lines().next().unwrap_or("invalid arguments");
            eprintln!("irlab: {}", first.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    irlab::cli::init_logging();
    match irlab::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("irlab: {err:#}");
            ExitCode::from(irlab::cli::exit_code(&err))
        }
    }
}
