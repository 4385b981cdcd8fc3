use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match irlab::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) if !err.use_stderr() => {
            // --help and --version go to stdout, which can fail like any output (a full disk).
            use std::io::Write;
            return match err.print().and_then(|()| std::io::stdout().flush()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("irlab: cannot print to stdout: {e}");
                    ExitCode::from(1)
                }
            };
        }
        Err(err) => {
            // One line: clap's message up to its first blank line, without the usage block.
            let rendered = err.render().to_string();
            let message: Vec<&str> = rendered
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            eprintln!("irlab: {}", message.join(" ").trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    match irlab::cli::init_logging().and_then(|()| irlab::cli::run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) if is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("irlab: {}", irlab::error::one_line(&err));
            ExitCode::from(irlab::error::exit_code(&err))
        }
    }
}

/// Output piped into a program that stopped reading (`irlab env | head`) is not an error.
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
