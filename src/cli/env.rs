//! `irlab env`: the task for people — its states in words and its transition table.

use crate::task::{self, ACTING_STATES, Action, REGULAR_STATES};
use std::io::Write;

#[derive(Debug, Clone, clap::Args)]
pub struct EnvArgs {
    /// text (states and a transition table) or csv (one row per state-action pair).
    #[arg(long, default_value = "text", value_parser = ["text", "csv"])]
    pub format: String,
}

pub fn run(args: EnvArgs) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if args.format == "csv" {
        // Failure reasons hold commas: the csv writer quotes them.
        let mut csv = csv::Writer::from_writer(out);
        csv.write_record(["state", "action", "next_state", "action_name", "failure"])?;
        for s in 0..ACTING_STATES as u8 {
            for a in Action::ALL {
                let (next, failure) = match task::transition(s, a) {
                    Ok(n) => (n.to_string(), String::new()),
                    Err(f) => ("-1".to_string(), f.to_string()),
                };
                let code = a.code().to_string();
                csv.write_record([&s.to_string(), &code, &next, a.name(), &failure])?;
            }
        }
        csv.flush()?;
        return Ok(());
    }
    writeln!(out, "States (Table II numbering; 0 is initial, 45 final):")?;
    for s in 0..REGULAR_STATES as u8 {
        writeln!(out, "{s:>4}  {}", task::describe_state(s))?;
    }
    writeln!(out, "\nActions (Table III codes):")?;
    for a in Action::ALL {
        writeln!(out, "{:>4}  {:03b}  {}", a.code(), a.code(), a.name())?;
    }
    writeln!(
        out,
        "\nTransitions: the next state of each (state, action); '-' leads to the failed state."
    )?;
    write!(out, "state")?;
    for a in Action::ALL {
        write!(out, " {:>11}", a.name())?;
    }
    writeln!(out)?;
    for s in 0..ACTING_STATES as u8 {
        write!(out, "{s:>5}")?;
        for a in Action::ALL {
            match task::transition(s, a) {
                Ok(n) => write!(out, " {n:>11}")?,
                Err(_) => write!(out, " {:>11}", "-")?,
            }
        }
        writeln!(out)?;
    }
    writeln!(
        out,
        "\n113 of the 360 pairs are afforded; `irlab env --format csv` lists every pair with the reason of each failure."
    )?;
    Ok(())
}
