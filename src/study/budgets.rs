//! `irlab study budgets`: every teaching strategy at advice budgets from 0 to unlimited, against
//! `aff` without advice, 100 episodes each — Torrey & Taylor's and Amir et al.'s questions on
//! the table-cleaning task: when should a limited budget be spent, who should start the
//! exchange, and how much of the teacher's attention does it take?

use super::{StudyOptions, StudySummary, SweepData, clearly_above, with_ci};
use crate::engine::Strategy;
use crate::params::defaults;
use crate::reproduce::figures::{Figure, Mark, Series, XAxis};
use crate::reproduce::report::{Block, cell};
use irlab_schemas::rows::SummaryRow;
use plotters::prelude::{RGBColor, SeriesLabelPosition};

/// The strategies that spend a budget (Advise labels instead of advising).
pub const STRATEGIES: [Strategy; 8] = [
    Strategy::Random,
    Strategy::Early,
    Strategy::Importance,
    Strategy::Mistake,
    Strategy::Predictive,
    Strategy::AskUncertain,
    Strategy::AskImportant,
    Strategy::Joint,
];
/// The finite budgets; every strategy also runs unlimited.
pub const BUDGETS: [u64; 8] = [0, 10, 25, 50, 100, 250, 500, 1000];
/// The budget of the learning-curve and timing figures.
pub const SHOWN_BUDGET: u64 = 100;
pub const EPISODES: u32 = 100;

/// A strategy's colour in every figure.
const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// The files the study writes beside `data/` and the report.
pub const FIGURES: [&str; 4] = [
    "budget-curve",
    "learning-curves",
    "advice-timing",
    "attention",
];

/// The point of strategy `s` (index into `STRATEGIES`) at budget index `b` (`BUDGETS.len()` is
/// unlimited), and of aff: the grid first (strategy slowest), then the unlimited points, then aff.
fn point(s: usize, b: usize) -> u32 {
    if b < BUDGETS.len() {
        (s * BUDGETS.len() + b) as u32
    } else {
        (STRATEGIES.len() * BUDGETS.len() + s) as u32
    }
}

fn aff_point() -> u32 {
    (STRATEGIES.len() * (BUDGETS.len() + 1)) as u32
}

fn budget_name(b: usize) -> String {
    BUDGETS
        .get(b)
        .map_or("unlimited".to_string(), |v| v.to_string())
}

/// The sweep file of the study.
pub fn sweep_toml(opts: &StudyOptions) -> String {
    let names: Vec<String> = STRATEGIES
        .iter()
        .map(|s| format!("\"{}\"", s.name()))
        .collect();
    let budgets: Vec<String> = BUDGETS.iter().map(|b| b.to_string()).collect();
    let mut text = format!(
        "# irlab study budgets: every teaching strategy at every budget, and aff without advice.\n# Rerun with `irlab sweep THIS_FILE --out DIR`.\nname = \"budgets\"\nruns = {}\nepisodes = {EPISODES}\nseed = 1\n\n[params]\nmethod = \"irl\"\nreading = \"{}\"\nthreshold = {}\nask_threshold = {}\n\n[grid]\nadvice = [{}]\nbudget = [{}]\n",
        opts.runs,
        opts.reading,
        defaults::THRESHOLD,
        defaults::ASK_THRESHOLD,
        names.join(", "),
        budgets.join(", ")
    );
    for s in STRATEGIES {
        text.push_str(&format!(
            "\n# {} with an unlimited budget\n[[points]]\nadvice = \"{}\"\n",
            s.name(),
            s.name()
        ));
    }
    text.push_str("\n# No advice: RL with contextual affordances\n[[points]]\nmethod = \"aff\"\n");
    text
}

/// Runs the study.
pub fn run(opts: &StudyOptions) -> anyhow::Result<StudySummary> {
    super::run_study(
        opts,
        &super::Study {
            name: "budgets",
            figures: &FIGURES,
            sweep_toml,
            figures_of: figures,
            findings,
            blocks,
        },
    )
}

/// Positions of the budgets on the categorical axis of `budget-curve.svg`.
fn budget_axis() -> XAxis {
    XAxis {
        label: "advice budget per run".into(),
        range: -0.3..BUDGETS.len() as f64 + 0.3,
        names: (0..=BUDGETS.len())
            .map(|b| {
                (
                    b as f64,
                    BUDGETS.get(b).map_or("∞".to_string(), |v| v.to_string()),
                )
            })
            .collect(),
    }
}

fn figures(data: &SweepData, runs: u64) -> Vec<Figure> {
    let subtitle = format!(
        "{runs} runs × {EPISODES} episodes per point; shaded: 95 % confidence interval of the mean"
    );
    let aff = data.summary(aff_point());
    let budget_index = BUDGETS.iter().position(|&b| b == SHOWN_BUDGET).unwrap();
    let mut curve = Vec::new();
    let mut attention = Vec::new();
    let mut learning = Vec::new();
    let mut timing = Vec::new();
    for (s, strategy) in STRATEGIES.iter().enumerate() {
        let rows: Vec<&SummaryRow> = (0..=BUDGETS.len())
            .map(|b| data.summary(point(s, b)))
            .collect();
        curve.push(Series {
            label: strategy.name().into(),
            color: COLORS[s],
            mark: Mark::LineDots,
            points: rows
                .iter()
                .enumerate()
                .map(|(b, r)| (b as f64, r.auc_reward))
                .collect(),
            band: rows
                .iter()
                .enumerate()
                .filter_map(|(b, r)| {
                    let h = r.auc_reward_ci95?;
                    Some((b as f64, r.auc_reward - h, r.auc_reward + h))
                })
                .collect(),
        });
        attention.push(Series {
            label: strategy.name().into(),
            color: COLORS[s],
            mark: Mark::LineDots,
            points: rows.iter().map(|r| (r.attention, r.auc_reward)).collect(),
            band: Vec::new(),
        });
        let shown = data.rows(point(s, budget_index));
        learning.push(Series {
            label: strategy.name().into(),
            color: COLORS[s],
            mark: Mark::Line { width: 2 },
            points: shown
                .iter()
                .map(|r| (r.episode as f64, r.mean_steps))
                .collect(),
            band: shown
                .iter()
                .filter_map(|r| {
                    let h = r.ci95_steps?;
                    Some((r.episode as f64, r.mean_steps - h, r.mean_steps + h))
                })
                .collect(),
        });
        let total = (SHOWN_BUDGET * shown.first().map_or(1, |r| r.runs)) as f64;
        let mut spent = 0.0;
        timing.push(Series {
            label: strategy.name().into(),
            color: COLORS[s],
            mark: Mark::Line { width: 2 },
            points: shown
                .iter()
                .map(|r| {
                    spent += r.advice_given as f64;
                    (r.episode as f64, spent / total)
                })
                .collect(),
            band: Vec::new(),
        });
    }
    let aff_rows = data.rows(aff_point());
    let black = RGBColor(0, 0, 0);
    curve.push(Series {
        label: "aff (no advice)".into(),
        color: black,
        mark: Mark::Dashed,
        points: vec![
            (0.0, aff.auc_reward),
            (BUDGETS.len() as f64, aff.auc_reward),
        ],
        band: Vec::new(),
    });
    learning.push(Series {
        label: "aff (no advice)".into(),
        color: black,
        mark: Mark::Line { width: 2 },
        points: aff_rows
            .iter()
            .map(|r| (r.episode as f64, r.mean_steps))
            .collect(),
        band: Vec::new(),
    });
    let max_attention = attention
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    attention.push(Series {
        label: "aff (no advice)".into(),
        color: black,
        mark: Mark::Crosses,
        points: vec![(0.0, aff.auc_reward)],
        band: Vec::new(),
    });
    vec![
        Figure {
            id: "budget-curve",
            caption:
                "Teaching on a budget: summed reward of 100 episodes against the advice budget"
                    .into(),
            subtitle: subtitle.clone(),
            y_label: "auc_reward (mean summed reward per run)".into(),
            x: budget_axis(),
            log_y: false,
            y_floor: None,
            series: curve,
            secondary: None,
            legend: SeriesLabelPosition::LowerRight,
        },
        Figure {
            id: "learning-curves",
            caption: format!(
                "Learning curves at a budget of {SHOWN_BUDGET}, and aff without advice"
            ),
            subtitle: subtitle.clone(),
            y_label: "actions per episode (log scale)".into(),
            x: XAxis::episodes(EPISODES),
            log_y: true,
            y_floor: None,
            series: learning,
            secondary: None,
            legend: SeriesLabelPosition::UpperRight,
        },
        Figure {
            id: "advice-timing",
            caption: format!(
                "When the advice was spent: share of a budget of {SHOWN_BUDGET} used by each episode"
            ),
            subtitle: format!(
                "{runs} runs per strategy; advice given, summed over runs, over runs × budget"
            ),
            y_label: "share of the budget spent".into(),
            x: XAxis::episodes(EPISODES),
            log_y: false,
            y_floor: None,
            series: timing,
            secondary: None,
            legend: SeriesLabelPosition::LowerRight,
        },
        Figure {
            id: "attention",
            caption: "The teacher's attention against the reward it buys (each dot a budget)"
                .into(),
            subtitle: format!(
                "{runs} runs per point; attention: steps the teacher watched or was asked, per run"
            ),
            y_label: "auc_reward (mean summed reward per run)".into(),
            x: XAxis {
                label: "teacher's attention per run (steps)".into(),
                range: 0.0..max_attention * 1.05,
                names: Vec::new(),
            },
            log_y: false,
            y_floor: None,
            series: attention,
            secondary: None,
            legend: SeriesLabelPosition::LowerRight,
        },
    ]
}

/// What the numbers show, one sentence each, computed.
fn findings(data: &SweepData) -> Vec<String> {
    let aff = data.summary(aff_point());
    let at = |s: usize, b: usize| data.summary(point(s, b));
    let mut out = Vec::new();
    // Best strategy per budget, and whether it is clearly best.
    for b in 1..=BUDGETS.len() {
        let mut order: Vec<usize> = (0..STRATEGIES.len()).collect();
        order.sort_by(|&x, &y| at(y, b).auc_reward.total_cmp(&at(x, b).auc_reward));
        let (first, second) = (order[0], order[1]);
        out.push(format!(
            "Budget {}: {} reaches the highest auc_reward ({}){}.",
            budget_name(b),
            STRATEGIES[first].name(),
            with_ci(at(first, b).auc_reward, at(first, b).auc_reward_ci95),
            if clearly_above(at(first, b), at(second, b)) {
                format!(
                    ", clearly above {} (95 % intervals apart)",
                    STRATEGIES[second].name()
                )
            } else {
                format!(", within noise of {}", STRATEGIES[second].name())
            }
        ));
    }
    let shown = BUDGETS.iter().position(|&b| b == SHOWN_BUDGET).unwrap();
    let beat: Vec<&str> = (0..STRATEGIES.len())
        .filter(|&s| clearly_above(at(s, shown), aff))
        .map(|s| STRATEGIES[s].name())
        .collect();
    out.push(format!(
        "At a budget of {SHOWN_BUDGET}, {} of {} strategies clearly beat aff without advice ({}){}.",
        beat.len(),
        STRATEGIES.len(),
        with_ci(aff.auc_reward, aff.auc_reward_ci95),
        if beat.len() == STRATEGIES.len() {
            String::new()
        } else {
            format!(
                "; the others: {}",
                (0..STRATEGIES.len())
                    .filter(|&s| !beat.contains(&STRATEGIES[s].name()))
                    .map(|s| STRATEGIES[s].name())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    ));
    let early = STRATEGIES
        .iter()
        .position(|&s| s == Strategy::Early)
        .unwrap();
    for strategy in [Strategy::Mistake, Strategy::Importance] {
        let s = STRATEGIES.iter().position(|&x| x == strategy).unwrap();
        let above: Vec<String> = (1..BUDGETS.len())
            .filter(|&b| clearly_above(at(s, b), at(early, b)))
            .map(budget_name)
            .collect();
        out.push(format!(
            "{} is clearly above early at budgets {}.",
            strategy.name(),
            if above.is_empty() {
                "none".to_string()
            } else {
                above.join(", ")
            }
        ));
    }
    // Attention: what each step of the teacher's attention bought, at the shown budget and
    // with no budget at all.
    for (b, what) in [
        (shown, format!("at a budget of {SHOWN_BUDGET}")),
        (BUDGETS.len(), "with an unlimited budget".to_string()),
    ] {
        let gains: Vec<(usize, f64)> = (0..STRATEGIES.len())
            .filter(|&s| at(s, b).attention > 0.0)
            .map(|s| {
                (
                    s,
                    (at(s, b).auc_reward - aff.auc_reward) / at(s, b).attention,
                )
            })
            .collect();
        if let Some(&(best, gain)) = gains.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
            out.push(format!(
                "Per step of the teacher's attention, {} buys the most reward {what}: {:.4} per step ({:.0} steps of attention per run, auc_reward {}).",
                STRATEGIES[best].name(),
                gain,
                at(best, b).attention,
                with_ci(at(best, b).auc_reward, at(best, b).auc_reward_ci95)
            ));
        }
    }
    let spent: Vec<String> = (0..STRATEGIES.len())
        .map(|s| {
            format!(
                "{} {}",
                STRATEGIES[s].name(),
                at(s, shown)
                    .budget_spent_by_episode
                    .map_or("never".to_string(), |e| format!("{e:.1}"))
            )
        })
        .collect();
    out.push(format!(
        "A budget of {SHOWN_BUDGET} runs out, on average, in episode: {}.",
        spent.join("; ")
    ));
    out
}

fn blocks(opts: &StudyOptions, data: &SweepData, findings: &[String], seconds: f64) -> Vec<Block> {
    let mut b = vec![
        Block::Heading(1, "Teaching on a budget: strategies compared".into()),
        Block::Paragraph(format!(
            "Every teaching strategy of irlab (SPEC.md's interactive RL with the frozen trainer as teacher) at advice budgets {} and unlimited, against RL with contextual affordances without advice (`aff`): {} runs × {EPISODES} episodes per point, seed 1, the **{}** reading of the paper, the learned affordances, C = 1. Thresholds, chosen once: the teacher's importance threshold t = {} (about half the states of the default trainer have I_T(s) ≥ t) and the student's t_ask = {}; `random` advises with L = {}. {} points ran through the sweep server in {:.2} s.",
            BUDGETS.map(|b| b.to_string()).join(", "),
            opts.runs,
            opts.reading,
            defaults::THRESHOLD,
            defaults::ASK_THRESHOLD,
            defaults::FEEDBACK,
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
    b.push(Block::Paragraph(
        "auc_reward is the mean over runs of the reward summed over all episodes (95 % CI); advice given, asks and attention are means per run; the budget runs out in the episode given (mean over the runs where it did); episode to threshold is the first episode from which the 10-episode moving average of actions stays ≤ 18.".into(),
    ));
    let aff = data.summary(aff_point());
    for (s, strategy) in STRATEGIES.iter().enumerate() {
        b.push(Block::Heading(2, format!("Strategy `{}`", strategy.name())));
        let rows = (0..=BUDGETS.len())
            .map(|bi| {
                let r = data.summary(point(s, bi));
                vec![
                    budget_name(bi),
                    with_ci(r.auc_reward, r.auc_reward_ci95),
                    format!("{:+.2}", r.auc_reward - aff.auc_reward),
                    format!("{:.1}", r.advice_given),
                    format!("{:.1}", r.asks),
                    format!("{:.1}", r.attention),
                    r.budget_spent_by_episode
                        .map_or("—".into(), |e| format!("{e:.1}")),
                    r.episode_to_threshold.map_or("—".into(), |e| e.to_string()),
                    format!("{:.3}", r.reward_first_10),
                ]
            })
            .collect();
        b.push(Block::Table {
            header: [
                "budget",
                "auc_reward",
                "vs aff",
                "advice given",
                "asks",
                "attention",
                "budget out (episode)",
                "episode to threshold",
                "reward, episodes 1–10",
            ]
            .map(String::from)
            .to_vec(),
            rows,
            numeric: true,
        });
    }
    b.push(Block::Paragraph(cell(&format!(
        "aff without advice: auc_reward {}, episode to threshold {}.",
        with_ci(aff.auc_reward, aff.auc_reward_ci95),
        aff.episode_to_threshold
            .map_or("—".into(), |e| e.to_string())
    ))));
    b
}
