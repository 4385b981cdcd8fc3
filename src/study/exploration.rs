//! `irlab study exploration`: the paper's future work measured. Classic RL, RL with contextual
//! affordances and interactive RL (L = 0.3, C = 1) under each exploration rule (ε-greedy,
//! softmax, VDBE, VDBE-softmax) — does a stronger base learner need fewer advised actions? —
//! and advice (`random`) against critique (`advise`) for L ∈ {0.1, 0.3, 0.5} × C ∈ {0.6, 0.8,
//! 1.0}.

use super::{StudyOptions, StudySummary, SweepData, clearly_above, with_ci};
use crate::engine::explore::ExplorationKind;
use crate::reproduce::figures::{Figure, Mark, Series, XAxis, moving_average_series};
use crate::reproduce::report::Block;
use irlab_schemas::rows::SummaryRow;
use plotters::prelude::{RGBColor, SeriesLabelPosition};

pub const EXPLORATIONS: [ExplorationKind; 4] = ExplorationKind::ALL;
pub const RL_EPISODES: u32 = 1000;
pub const EPISODES: u32 = 100;
/// L of the interactive-RL curves.
pub const IRL_FEEDBACK: f64 = 0.3;
pub const FEEDBACKS: [f64; 3] = [0.1, 0.3, 0.5];
pub const CONSISTENCIES: [f64; 3] = [0.6, 0.8, 1.0];
/// Advice and critique.
const TEACHERS: [&str; 2] = ["random", "advise"];

const COLORS: [RGBColor; 4] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

pub const FIGURES: [&str; 3] = [
    "exploration-success",
    "exploration-actions",
    "advice-vs-critique",
];

/// Point ids: rl, aff, irl for each exploration, then advice and critique over L × C.
fn rl_point(e: usize) -> u32 {
    e as u32
}
fn aff_point(e: usize) -> u32 {
    (EXPLORATIONS.len() + e) as u32
}
fn irl_point(e: usize) -> u32 {
    (2 * EXPLORATIONS.len() + e) as u32
}
fn teacher_point(l: usize, c: usize, t: usize) -> u32 {
    (3 * EXPLORATIONS.len() + (l * CONSISTENCIES.len() + c) * TEACHERS.len() + t) as u32
}

/// The sweep file of the study.
pub fn sweep_toml(opts: &StudyOptions) -> String {
    let mut text = format!(
        "# irlab study exploration: the exploration rules under rl, aff and irl, and advice against critique.\n# Rerun with `irlab sweep THIS_FILE --out DIR`.\nname = \"exploration\"\nruns = {}\nepisodes = {EPISODES}\nseed = 1\n\n[params]\nreading = \"{}\"\n",
        opts.runs, opts.reading
    );
    for (method, episodes, extra) in [
        ("rl", RL_EPISODES, String::new()),
        ("aff", EPISODES, String::new()),
        (
            "irl",
            EPISODES,
            format!("feedback = {IRL_FEEDBACK}\nconsistency = 1.0\n"),
        ),
    ] {
        for e in EXPLORATIONS {
            text.push_str(&format!(
                "\n[[points]]\nmethod = \"{method}\"\nepisodes = {episodes}\nexploration = \"{}\"\n{extra}",
                e.name()
            ));
        }
    }
    for l in FEEDBACKS {
        for c in CONSISTENCIES {
            for t in TEACHERS {
                text.push_str(&format!(
                    "\n[[points]]\nmethod = \"irl\"\nadvice = \"{t}\"\nfeedback = {l}\nconsistency = {c}\n"
                ));
            }
        }
    }
    text
}

/// Runs the study.
pub fn run(opts: &StudyOptions) -> anyhow::Result<StudySummary> {
    super::run_study(
        opts,
        &super::Study {
            name: "exploration",
            figures: &FIGURES,
            sweep_toml,
            figures_of: figures,
            findings,
            blocks,
        },
    )
}

fn figures(data: &SweepData, runs: u64) -> Vec<Figure> {
    let mut success = Vec::new();
    let mut actions = Vec::new();
    for (e, kind) in EXPLORATIONS.iter().enumerate() {
        success.push(moving_average_series(
            &format!("rl, {}", kind.name()),
            COLORS[e],
            data.rows(rl_point(e)),
            |r| r.success_rate,
        ));
        for (label, p, mark) in [
            ("aff", aff_point(e), Mark::Line { width: 2 }),
            ("irl L = 0.3", irl_point(e), Mark::Dashed),
        ] {
            let rows = data.rows(p);
            actions.push(Series {
                label: format!("{label}, {}", kind.name()),
                color: COLORS[e],
                mark,
                points: rows
                    .iter()
                    .map(|r| (r.episode as f64, r.mean_steps))
                    .collect(),
                band: Vec::new(),
            });
        }
    }
    let mut critique = Vec::new();
    for (t, teacher) in TEACHERS.iter().enumerate() {
        for (c, consistency) in CONSISTENCIES.iter().enumerate() {
            let rows: Vec<&SummaryRow> = (0..FEEDBACKS.len())
                .map(|l| data.summary(teacher_point(l, c, t)))
                .collect();
            critique.push(Series {
                label: format!("{teacher}, C = {consistency}"),
                color: COLORS[c + 1],
                mark: if t == 0 { Mark::LineDots } else { Mark::Dashed },
                points: rows
                    .iter()
                    .enumerate()
                    .map(|(l, r)| (l as f64, r.auc_reward))
                    .collect(),
                band: rows
                    .iter()
                    .enumerate()
                    .filter_map(|(l, r)| {
                        let h = r.auc_reward_ci95?;
                        Some((l as f64, r.auc_reward - h, r.auc_reward + h))
                    })
                    .collect(),
            });
        }
    }
    vec![
        Figure {
            id: "exploration-success",
            caption: "Classic RL under each exploration rule: success rate".into(),
            subtitle: format!("{runs} runs; moving average over 50 episodes"),
            y_label: "success rate".into(),
            x: XAxis::episodes(RL_EPISODES),
            log_y: false,
            y_floor: None,
            series: success,
            secondary: None,
            legend: SeriesLabelPosition::UpperLeft,
        },
        Figure {
            id: "exploration-actions",
            caption: "RL with affordances (solid) and interactive RL, L = 0.3 (dashed), under each exploration rule".into(),
            subtitle: format!("mean over {runs} runs per episode"),
            y_label: "actions per episode (log scale)".into(),
            x: XAxis::episodes(EPISODES),
            log_y: true,
            y_floor: None,
            series: actions,
            secondary: None,
            legend: SeriesLabelPosition::UpperRight,
        },
        Figure {
            id: "advice-vs-critique",
            caption: "Advice (random, solid) against critique (advise, dashed): summed reward of 100 episodes".into(),
            subtitle: format!("{runs} runs per point; shaded: 95 % confidence interval"),
            y_label: "auc_reward (mean summed reward per run)".into(),
            x: XAxis {
                label: "probability of feedback L".into(),
                range: -0.2..FEEDBACKS.len() as f64 - 0.8,
                names: FEEDBACKS
                    .iter()
                    .enumerate()
                    .map(|(l, v)| (l as f64, v.to_string()))
                    .collect(),
            },
            log_y: false,
            y_floor: None,
            series: critique,
            secondary: None,
            legend: SeriesLabelPosition::LowerRight,
        },
    ]
}

fn findings(data: &SweepData) -> Vec<String> {
    let mut out = Vec::new();
    let aff = |e: usize| data.summary(aff_point(e));
    let irl = |e: usize| data.summary(irl_point(e));
    let rl_success = |e: usize| {
        let rows = data.rows(rl_point(e));
        let last = &rows[rows.len().saturating_sub(100)..];
        last.iter().map(|r| r.success_rate).sum::<f64>() / last.len() as f64
    };
    let strongest = (0..EXPLORATIONS.len())
        .max_by(|&a, &b| aff(a).auc_reward.total_cmp(&aff(b).auc_reward))
        .unwrap();
    out.push(format!(
        "The strongest base learner (aff's auc_reward) is {}: {} against ε-greedy's {}.",
        EXPLORATIONS[strongest].name(),
        with_ci(aff(strongest).auc_reward, aff(strongest).auc_reward_ci95),
        with_ci(aff(0).auc_reward, aff(0).auc_reward_ci95)
    ));
    let parts: Vec<String> = (0..EXPLORATIONS.len())
        .map(|e| format!("{} {:.1} %", EXPLORATIONS[e].name(), 100.0 * rl_success(e)))
        .collect();
    out.push(format!(
        "Classic RL's success over its last 100 episodes: {}.",
        parts.join(", ")
    ));
    // The paper's hypothesis: a stronger base learner needs fewer advised actions to reach the
    // same (or a better) reward.
    let (s, g) = (irl(strongest), irl(0));
    let holds = strongest != 0
        && s.advice_followed < g.advice_followed
        && s.auc_reward + s.auc_reward_ci95.unwrap_or(0.0)
            >= g.auc_reward - g.auc_reward_ci95.unwrap_or(0.0);
    out.push(format!(
        "The paper's hypothesis — a stronger base learner needs less advice — {}: with L = {IRL_FEEDBACK}, {} took {:.1} advised actions per run for an auc_reward of {}, ε-greedy {:.1} for {}.",
        if holds {
            "holds here"
        } else if strongest == 0 {
            "is not tested here: ε-greedy is already the strongest base learner"
        } else {
            "does not hold here"
        },
        EXPLORATIONS[strongest].name(),
        s.advice_followed,
        with_ci(s.auc_reward, s.auc_reward_ci95),
        g.advice_followed,
        with_ci(g.auc_reward, g.auc_reward_ci95)
    ));
    let mut advice_wins = 0;
    let mut critique_wins = 0;
    for l in 0..FEEDBACKS.len() {
        for c in 0..CONSISTENCIES.len() {
            let (a, k) = (
                data.summary(teacher_point(l, c, 0)),
                data.summary(teacher_point(l, c, 1)),
            );
            if clearly_above(a, k) {
                advice_wins += 1;
            } else if clearly_above(k, a) {
                critique_wins += 1;
            }
        }
    }
    let cells = FEEDBACKS.len() * CONSISTENCIES.len();
    out.push(format!(
        "Advice against critique over {cells} settings of L × C: advice is clearly ahead in {advice_wins}, critique in {critique_wins}, the rest within noise."
    ));
    out
}

fn blocks(opts: &StudyOptions, data: &SweepData, findings: &[String], seconds: f64) -> Vec<Block> {
    let mut b = vec![
        Block::Heading(1, "Exploration rules, and advice against critique".into()),
        Block::Paragraph(format!(
            "The paper's future work on the table-cleaning task: classic RL ({RL_EPISODES} episodes), RL with contextual affordances and interactive RL with L = {IRL_FEEDBACK}, C = 1 ({EPISODES} episodes) under ε-greedy (ε = 0.1), softmax (τ = 0.1), VDBE (σ = 1, ε₀ = 1) and VDBE-softmax; and the paper's advice (`random`: the best afforded action with probability C) against Advise's critique (`advise`: right/wrong labels of the student's action, flipped with probability 1 − C, Ĉ = C) for L ∈ {{0.1, 0.3, 0.5}} × C ∈ {{0.6, 0.8, 1.0}}. {} runs per point, seed 1, the **{}** reading; {} points through the sweep server in {:.2} s.",
            opts.runs,
            opts.reading,
            data.summary.len(),
            seconds
        )),
        Block::Paragraph("Rerun with:".into()),
        Block::Code(opts.command.clone()),
        Block::Heading(2, "What it shows".into()),
        Block::List(findings.to_vec()),
    ];
    for id in FIGURES {
        b.push(Block::Figure(id.into(), id.into()));
    }
    b.push(Block::Heading(2, "Exploration rules".into()));
    b.push(Block::Table {
        header: [
            "exploration",
            "rl: auc_reward",
            "aff: auc_reward",
            "aff: actions in episode 1",
            "aff: episode to threshold",
            "irl: auc_reward",
            "irl: advised actions per run",
        ]
        .map(String::from)
        .to_vec(),
        rows: (0..EXPLORATIONS.len())
            .map(|e| {
                let (rl, aff, irl) = (
                    data.summary(rl_point(e)),
                    data.summary(aff_point(e)),
                    data.summary(irl_point(e)),
                );
                vec![
                    EXPLORATIONS[e].name().to_string(),
                    with_ci(rl.auc_reward, rl.auc_reward_ci95),
                    with_ci(aff.auc_reward, aff.auc_reward_ci95),
                    format!("{:.1}", data.rows(aff_point(e))[0].mean_steps),
                    aff.episode_to_threshold
                        .map_or("—".into(), |v| v.to_string()),
                    with_ci(irl.auc_reward, irl.auc_reward_ci95),
                    format!("{:.1}", irl.advice_followed),
                ]
            })
            .collect(),
        numeric: true,
    });
    b.push(Block::Heading(2, "Advice against critique".into()));
    let mut rows = Vec::new();
    for (l, feedback) in FEEDBACKS.iter().enumerate() {
        for (c, consistency) in CONSISTENCIES.iter().enumerate() {
            let (a, k) = (
                data.summary(teacher_point(l, c, 0)),
                data.summary(teacher_point(l, c, 1)),
            );
            rows.push(vec![
                feedback.to_string(),
                consistency.to_string(),
                with_ci(a.auc_reward, a.auc_reward_ci95),
                format!("{:.1}", a.advice_followed),
                with_ci(k.auc_reward, k.auc_reward_ci95),
                format!("{:.1} ({:.1} right)", k.feedback_given, k.feedback_right),
                if clearly_above(a, k) {
                    "advice".into()
                } else if clearly_above(k, a) {
                    "critique".into()
                } else {
                    "within noise".into()
                },
            ]);
        }
    }
    b.push(Block::Table {
        header: [
            "L",
            "C",
            "advice: auc_reward",
            "advised actions per run",
            "critique: auc_reward",
            "labels per run",
            "ahead",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        numeric: true,
    });
    b
}
