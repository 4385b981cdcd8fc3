//! `irlab trainer-table`: a trainer file's Q-table as CSV, for programs that do not read
//! irlab's binary files (the Python advisor in `scripts/advisor.py`, a spreadsheet).

use super::input_error;
use crate::task::{ACTIONS, REGULAR_STATES};
use crate::trainer::Trainer;
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct TrainerTableArgs {
    /// The trainer file (from `irlab train-trainer`).
    #[arg(long)]
    pub trainer: PathBuf,
}

/// The header row: `state,a0,…,a7`.
pub fn header() -> String {
    let mut row = String::from("state");
    for a in 0..ACTIONS {
        row.push_str(&format!(",a{a}"));
    }
    row
}

/// One row per regular state: the state number, then Q(s, a) for the 8 action codes, each the
/// shortest text that reads back as the same f32 (Ryū).
pub fn rows(q: &[f32]) -> impl Iterator<Item = String> + '_ {
    (0..REGULAR_STATES).map(move |s| {
        let mut row = s.to_string();
        let mut buffer = ryu::Buffer::new();
        for &v in &q[s * ACTIONS..(s + 1) * ACTIONS] {
            row.push(',');
            row.push_str(buffer.format(v));
        }
        row
    })
}

pub fn run(args: TrainerTableArgs) -> anyhow::Result<()> {
    let trainer = Trainer::load(&args.trainer).map_err(input_error)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    writeln!(out, "{}", header())?;
    for row in rows(trainer.q()) {
        writeln!(out, "{row}")?;
    }
    out.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_reads_back_as_the_same_f32() {
        let mut q: Vec<f32> = (0..REGULAR_STATES * ACTIONS)
            .map(|i| (i as f32 * 0.1 - 3.0) / 7.0)
            .collect();
        q[..4].copy_from_slice(&[f32::MIN_POSITIVE, 1e-30, -0.0, 12345.678]);
        let back: Vec<f32> = rows(&q)
            .flat_map(|r| {
                r.split(',')
                    .skip(1)
                    .map(|v| v.parse().unwrap())
                    .collect::<Vec<f32>>()
            })
            .collect();
        assert_eq!(back.len(), q.len());
        for (a, b) in q.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(header(), "state,a0,a1,a2,a3,a4,a5,a6,a7");
    }
}
