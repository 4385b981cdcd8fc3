//! The readings of the paper side by side (SPEC.md §2b): the paper's headline numbers of
//! Fig. 10–12 against each reading's, and which reading is closer to the paper — decided by the
//! numbers: first the orderings that hold, then the distance of the headline numbers.

use super::findings::{Findings, Unit, Verdict, value_of};
use crate::params::Reading;
use serde::{Deserialize, Serialize};

/// A number the paper states for Fig. 10–12, and where this run measures it.
struct Headline {
    figure: &'static str,
    key: &'static str,
    curve: &'static str,
    paper: f64,
    /// The paper's words.
    claim: &'static str,
}

/// The paper's headline numbers (SPEC.md §4; the approximate ones as stated).
const HEADLINES: [Headline; 7] = [
    Headline {
        figure: "fig10",
        key: "first_success",
        curve: "rl",
        paper: 400.0,
        claim: "rl: no success before ~400 episodes",
    },
    Headline {
        figure: "fig10",
        key: "ma50_success_at_end",
        curve: "rl",
        paper: 0.35,
        claim: "rl: success reaches ~35 % by episode 1000",
    },
    Headline {
        figure: "fig10",
        key: "mean_actions_1_1",
        curve: "aff",
        paper: 101.0,
        claim: "aff: ~100 actions in episode 1",
    },
    Headline {
        figure: "fig11",
        key: "episode_of_lowest_ma50_reward",
        curve: "rl",
        paper: 600.0,
        claim: "rl: reward falls until ~600 episodes",
    },
    Headline {
        figure: "fig11",
        key: "ma50_reward_at_end",
        curve: "rl",
        paper: -0.4,
        claim: "rl: reward rises toward ≈ −0.4",
    },
    Headline {
        figure: "fig12",
        key: "mean_reward_1_1",
        curve: "aff",
        paper: -0.0024,
        claim: "aff: reward −0.0024 in episode 1",
    },
    Headline {
        figure: "fig12",
        key: "first_reward_above_0.8",
        curve: "aff",
        paper: 60.0,
        claim: "aff: reward > 0.8 after ~60 episodes",
    },
];

/// How far a measured number is from the paper's: |v − p| / (|v| + |p|), from 0 (equal) to 1
/// (opposite signs, or not measured at all). Unit-free, so that episodes, rates and rewards
/// count alike, and bounded, so that one wild number cannot outweigh the rest.
pub fn distance(value: Option<f64>, paper: f64) -> f64 {
    match value {
        None => 1.0,
        Some(v) if v == paper => 0.0,
        Some(v) => ((v - paper).abs() / (v.abs() + paper.abs())).min(1.0),
    }
}

/// One reading's number for a headline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadingValue {
    pub reading: String,
    pub value: Option<f64>,
    pub text: String,
    pub distance: f64,
}

/// A headline number of the paper against every reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadlineRow {
    pub figure: String,
    pub key: String,
    pub curve: String,
    pub claim: String,
    pub unit: Unit,
    pub paper: f64,
    pub paper_text: String,
    pub values: Vec<ReadingValue>,
}

/// How close one reading came to the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadingScore {
    pub reading: String,
    pub orderings_holding: usize,
    pub orderings: usize,
    /// Mean of the headline numbers' distances.
    pub headline_distance: f64,
}

/// The readings side by side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub headlines: Vec<HeadlineRow>,
    pub scores: Vec<ReadingScore>,
    /// The reading closer to the paper.
    pub closer: String,
    /// Why, in words, from the scores.
    pub reason: String,
}

/// The score of one reading's findings.
pub fn score(reading: Reading, findings: &Findings) -> ReadingScore {
    let distances: Vec<f64> = HEADLINES
        .iter()
        .map(|h| distance(headline_value(findings, h), h.paper))
        .collect();
    ReadingScore {
        reading: reading.name().into(),
        orderings_holding: findings
            .orderings
            .iter()
            .filter(|o| o.verdict == Verdict::Holds)
            .count(),
        orderings: findings.orderings.len(),
        headline_distance: distances.iter().sum::<f64>() / distances.len() as f64,
    }
}

fn headline_value(findings: &Findings, h: &Headline) -> Option<f64> {
    let figure = findings.figures.iter().find(|f| f.id == h.figure)?;
    value_of(figure, h.key, h.curve)
}

fn unit_of(findings: &Findings, h: &Headline) -> Unit {
    findings
        .figures
        .iter()
        .find(|f| f.id == h.figure)
        .and_then(|f| f.measures.iter().find(|m| m.key == h.key))
        .map_or(Unit::Actions, |m| m.unit)
}

/// The readings' findings side by side; `results` in the order the report shows them.
pub fn compare(results: &[(Reading, &Findings)]) -> Comparison {
    assert!(!results.is_empty(), "at least one reading to compare");
    let headlines = HEADLINES
        .iter()
        .map(|h| {
            let unit = unit_of(results[0].1, h);
            HeadlineRow {
                figure: h.figure.into(),
                key: h.key.into(),
                curve: h.curve.into(),
                claim: h.claim.into(),
                unit,
                paper: h.paper,
                paper_text: format!("≈ {}", unit.format(Some(h.paper), 0)),
                values: results
                    .iter()
                    .map(|(reading, findings)| {
                        let value = headline_value(findings, h);
                        let episodes = findings
                            .figures
                            .iter()
                            .find(|f| f.id == h.figure)
                            .map_or(0, |f| f.episodes);
                        ReadingValue {
                            reading: reading.name().into(),
                            value,
                            text: unit.format(value, episodes),
                            distance: distance(value, h.paper),
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    let scores: Vec<ReadingScore> = results.iter().map(|(r, f)| score(*r, f)).collect();
    let best = scores
        .iter()
        .enumerate()
        .min_by(|(_, a), (_, b)| {
            b.orderings_holding
                .cmp(&a.orderings_holding)
                .then(a.headline_distance.total_cmp(&b.headline_distance))
        })
        .map(|(i, _)| i)
        .expect("not empty");
    let closer = &scores[best];
    let reason = if scores.len() == 1 {
        format!("only the {} reading was run", closer.reading)
    } else {
        let others: Vec<String> = scores
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != best)
            .map(|(_, s)| {
                format!(
                    "the {} reading's {} of {} and {:.3}",
                    s.reading, s.orderings_holding, s.orderings, s.headline_distance
                )
            })
            .collect();
        let tie = scores
            .iter()
            .enumerate()
            .any(|(i, s)| i != best && s.orderings_holding == closer.orderings_holding);
        format!(
            "{} of {} orderings hold and the headline numbers of Fig. 10–12 lie at a mean distance of {:.3} from the paper's, against {}{}",
            closer.orderings_holding,
            closer.orderings,
            closer.headline_distance,
            others.join(", "),
            if tie {
                " (as many orderings hold, so the headline numbers decide)"
            } else {
                ""
            }
        )
    };
    Comparison {
        headlines,
        closer: closer.reading.clone(),
        reason,
        scores,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_is_relative_bounded_and_zero_only_when_equal() {
        assert_eq!(distance(Some(400.0), 400.0), 0.0);
        assert_eq!(distance(None, 400.0), 1.0);
        assert!((distance(Some(300.0), 400.0) - 100.0 / 700.0).abs() < 1e-12);
        assert_eq!(distance(Some(0.5), -0.5), 1.0);
        assert!(distance(Some(-0.002), -0.0024) < distance(Some(-4.7), -0.0024));
    }
}
