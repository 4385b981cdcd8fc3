//! The paper's experiments (SPEC.md §4) as sweeps: which points each has, how each curve is
//! named in figures and reports, and the sweep file that runs it.

use crate::engine::Method;
use crate::params::Reading;

/// Episodes of the paper's experiments.
pub const BASELINE_EPISODES: u32 = 1000;
pub const IRL_EPISODES: u32 = 100;
/// The seed of every point: all curves share random numbers, so their differences are the
/// method's, not the draw's.
pub const SEED: u64 = 1;
/// The parameter values the paper varies (L, C and L0).
pub const LEVELS: [f64; 5] = [0.1, 0.3, 0.5, 0.7, 0.9];
/// η of the decaying-feedback experiment.
pub const DECAY: f64 = 0.95;
/// L of the consistency experiment.
pub const CONSISTENCY_FEEDBACK: f64 = 0.5;

/// One curve of an experiment: a sweep point and its name in figures and reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The sweep point's id (expansion order of the sweep file).
    pub point: u32,
    /// `rl`, `aff (L = 0)`, `L = 0.3`, `C = 0.5`, `L0 = 0.9`.
    pub label: String,
    pub method: Method,
    /// irl only: L (L0 for decaying feedback), C and η as the sweep resolves them.
    pub feedback: Option<f64>,
    pub consistency: Option<f64>,
    pub decay: Option<f64>,
}

/// One of the paper's experiments, run as one sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperExperiment {
    /// The sweep's name, its file `sweeps/NAME.toml` and its data directory `data/NAME`.
    pub name: &'static str,
    pub description: &'static str,
    pub episodes: u32,
    pub curves: Vec<Curve>,
    /// What the curves vary: "L", "C", "L0", or nothing for the baseline.
    pub varied: Option<&'static str>,
}

/// Episodes of a reproduction: the paper's, or fewer (for tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Length {
    pub baseline_episodes: u32,
    pub irl_episodes: u32,
}

impl Default for Length {
    fn default() -> Length {
        Length {
            baseline_episodes: BASELINE_EPISODES,
            irl_episodes: IRL_EPISODES,
        }
    }
}

impl Length {
    /// The paper's lengths.
    pub fn is_paper(&self) -> bool {
        *self == Length::default()
    }
}

fn aff(point: u32, label: &str) -> Curve {
    Curve {
        point,
        label: label.into(),
        method: Method::Aff,
        feedback: None,
        consistency: None,
        decay: None,
    }
}

fn irl(point: u32, label: String, feedback: f64, consistency: f64, decay: f64) -> Curve {
    Curve {
        point,
        label,
        method: Method::Irl,
        feedback: Some(feedback),
        consistency: Some(consistency),
        decay: Some(decay),
    }
}

/// The four experiments in the order they run: baseline (Fig. 10–12), feedback (13, 14),
/// consistency (15, 16), decay (17).
pub fn paper_experiments(length: Length) -> Vec<PaperExperiment> {
    let levels = LEVELS
        .iter()
        .copied()
        .enumerate()
        .map(|(i, v)| (i as u32, v));
    let reference = LEVELS.len() as u32;
    vec![
        PaperExperiment {
            name: "baseline",
            description: "Fig. 10-12: classic RL against RL with contextual affordances",
            episodes: length.baseline_episodes,
            curves: vec![
                Curve {
                    point: 0,
                    label: "rl".into(),
                    method: Method::Rl,
                    feedback: None,
                    consistency: None,
                    decay: None,
                },
                aff(1, "aff"),
            ],
            varied: None,
        },
        PaperExperiment {
            name: "feedback",
            description: "Fig. 13, 14: interactive RL, C = 1, probability of feedback L from 0.1 to 0.9, against aff (L = 0)",
            episodes: length.irl_episodes,
            curves: levels
                .clone()
                .map(|(i, l)| irl(i, format!("L = {l}"), l, 1.0, 1.0))
                .chain([aff(reference, "aff (L = 0)")])
                .collect(),
            varied: Some("L"),
        },
        PaperExperiment {
            name: "consistency",
            description: "Fig. 15, 16: interactive RL, L = 0.5, consistency C from 0.1 to 0.9, against aff",
            episodes: length.irl_episodes,
            curves: levels
                .clone()
                .map(|(i, c)| irl(i, format!("C = {c}"), CONSISTENCY_FEEDBACK, c, 1.0))
                .chain([aff(reference, "aff (L = 0)")])
                .collect(),
            varied: Some("C"),
        },
        PaperExperiment {
            name: "decay",
            description: "Fig. 17: interactive RL with decaying feedback, L0 from 0.1 to 0.9, eta = 0.95, C = 1, against aff",
            episodes: length.irl_episodes,
            curves: levels
                .map(|(i, l)| irl(i, format!("L0 = {l}"), l, 1.0, DECAY))
                .chain([aff(reference, "aff (L = 0)")])
                .collect(),
            varied: Some("L0"),
        },
    ]
}

impl PaperExperiment {
    /// The sweep file that runs this experiment with `runs` runs per point under `reading`.
    /// Its points expand in the order of `curves` (grid first, then the explicit aff point).
    pub fn sweep_toml(&self, runs: u64, reading: Reading) -> String {
        let mut text = format!(
            "# {}\n# Written by `irlab reproduce`; rerun with `irlab sweep THIS_FILE --out DIR`.\nname = \"{}\"\nruns = {runs}\nepisodes = {}\nseed = {SEED}\n\n[params]\nreading = \"{reading}\"\n",
            self.description, self.name, self.episodes
        );
        let levels = LEVELS.map(|v| v.to_string()).join(", ");
        match self.name {
            "baseline" => text.push_str("\n[[points]]\nmethod = \"rl\"\n\n[[points]]\nmethod = \"aff\"\n"),
            "feedback" => text.push_str(&format!(
                "method = \"irl\"\nconsistency = 1.0\n\n[grid]\nfeedback = [{levels}]\n"
            )),
            "consistency" => text.push_str(&format!(
                "method = \"irl\"\nfeedback = {CONSISTENCY_FEEDBACK}\n\n[grid]\nconsistency = [{levels}]\n"
            )),
            "decay" => text.push_str(&format!(
                "method = \"irl\"\nconsistency = 1.0\ndecay = {DECAY}\n\n[grid]\nfeedback = [{levels}]\n"
            )),
            other => unreachable!("no sweep file for experiment {other}"),
        }
        if self.varied.is_some() {
            // The paper's reference curve; irl-only values of [params] do not apply to it.
            text.push_str("\n# The reference: RL with contextual affordances and no advice (L = 0).\n[[points]]\nmethod = \"aff\"\n");
        }
        text
    }

    pub fn curve(&self, label: &str) -> &Curve {
        self.curves
            .iter()
            .find(|c| c.label == label)
            .unwrap_or_else(|| panic!("experiment {} has no curve {label}", self.name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::plan;
    use std::path::Path;

    #[test]
    fn every_sweep_file_expands_to_its_curves_in_order() {
        for exp in paper_experiments(Length::default()) {
            let plan = plan::parse(
                &exp.sweep_toml(7, Reading::Authors),
                "x.toml",
                Path::new("/"),
            )
            .unwrap();
            assert_eq!(plan.name, exp.name);
            assert_eq!((plan.runs, plan.seed), (7, SEED));
            assert_eq!(plan.points.len(), exp.curves.len(), "{}", exp.name);
            for (point, curve) in plan.points.iter().zip(&exp.curves) {
                assert_eq!(point.id, curve.point);
                assert_eq!(point.spec.method, curve.method, "{}", curve.label);
                assert_eq!(point.spec.episodes, exp.episodes);
                assert_eq!(point.spec.reading, Reading::Authors);
                if curve.method == Method::Irl {
                    let (l, c, eta) = point.spec.feedback_params();
                    assert_eq!(
                        (Some(l), Some(c), Some(eta)),
                        (curve.feedback, curve.consistency, curve.decay),
                        "{} {}",
                        exp.name,
                        curve.label
                    );
                } else {
                    assert_eq!(point.spec.feedback, None);
                }
            }
        }
    }
}
