//! Teaching strategies, exploration rules, Advise and evaluation episodes: hand-checked cases on
//! real runs, every engine against the reference, and their statistical behaviour with fixed
//! seeds and tolerances from the standard error.

use crate::common::{Everything, experiment, experiment_with, mean_and_se};
use irlab::affordances::Affordances;
use irlab::engine::batch;
use irlab::engine::kernel::Kernel;
use irlab::engine::parallel::{RangeQueue, run_threads};
use irlab::engine::reference::{self, Step};
use irlab::engine::{Experiment, Method, Strategy};
use irlab::params::ExperimentSpec;
use irlab::results::Tallies;

fn reference_all(exp: &Experiment, runs: std::ops::Range<u64>) -> Everything {
    let mut all = Everything::default();
    for run in runs {
        reference::run(exp, run, &mut all);
    }
    all
}

fn irl(strategy: Strategy, episodes: u32) -> ExperimentSpec {
    ExperimentSpec {
        method: Method::Irl,
        episodes,
        advice: Some(strategy),
        ..Default::default()
    }
}

/// Every strategy with its own parameters at values that make it act often.
fn every_strategy(episodes: u32) -> Vec<ExperimentSpec> {
    Strategy::ALL
        .into_iter()
        .map(|s| {
            let mut spec = irl(s, episodes);
            if s.uses_threshold() {
                spec.threshold = Some(0.05);
            }
            if s.uses_ask_threshold() {
                spec.ask_threshold = Some(if s == Strategy::AskImportant {
                    0.2
                } else {
                    0.3
                });
            }
            spec
        })
        .collect()
}

#[test]
fn early_with_a_budget_gives_exactly_the_budget_or_every_step_after_the_first() {
    for budget in [0u64, 7, 40, 1_000_000] {
        let exp = experiment(ExperimentSpec {
            budget: Some(budget),
            ..irl(Strategy::Early, 20)
        });
        let all = reference_all(&exp, 1..2);
        let given: u64 = all.episodes.values().map(|r| r.teaching.given as u64).sum();
        // Every episode ends in a stop state here (aff never fails or truncates with the
        // oracle), so it has steps − 1 choices after its first action.
        let choices: u64 = all.episodes.values().map(|r| r.steps as u64 - 1).sum();
        assert_eq!(given, budget.min(choices), "budget {budget}");
        let last = all.episodes.values().last().unwrap();
        assert_eq!(last.teaching.budget_left, Some(budget - given));
        let outs = all
            .episodes
            .values()
            .filter(|r| r.teaching.budget_out)
            .count();
        assert_eq!(outs, (budget > 0 && given == budget) as usize);
    }
}

#[test]
fn importance_above_every_state_never_advises_but_attends() {
    let exp = experiment(ExperimentSpec {
        threshold: Some(1e9),
        ..irl(Strategy::Importance, 10)
    });
    let all = reference_all(&exp, 0..20);
    for r in all.episodes.values() {
        assert_eq!((r.teaching.given, r.advised), (0, 0));
        assert_eq!(r.teaching.attention, r.steps - 1, "watched every step");
    }
}

#[test]
fn attention_asks_and_advice_count_as_the_table_says() {
    for spec in every_strategy(15) {
        let strategy = spec.advice.unwrap();
        let all = reference_all(&experiment(spec), 0..30);
        let mut asked_any = false;
        for r in all.episodes.values() {
            let t = &r.teaching;
            match strategy {
                Strategy::Random => {
                    assert_eq!(t.attention, t.given);
                    assert_eq!(t.asks, 0);
                }
                Strategy::Early
                | Strategy::Importance
                | Strategy::Mistake
                | Strategy::Predictive => {
                    assert_eq!(t.attention, r.steps - 1, "{strategy}");
                    assert_eq!(t.asks, 0);
                }
                Strategy::AskUncertain | Strategy::AskImportant => {
                    assert_eq!(t.attention, t.asks);
                    assert_eq!(t.given, t.asks, "{strategy}: every question answered");
                }
                Strategy::Joint => {
                    assert_eq!(t.attention, t.asks);
                    assert!(t.given <= t.asks, "joint never advises without a question");
                }
                Strategy::Advise => {
                    assert_eq!((t.given, t.attention, t.asks, r.advised), (0, 0, 0, 0));
                    assert_eq!(t.feedback_given, t.feedback_right + t.feedback_wrong);
                }
            }
            if strategy != Strategy::Advise {
                assert_eq!(
                    r.advised, t.given,
                    "{strategy}: follow = 1 follows every advice"
                );
                assert_eq!(t.feedback_given, 0);
            }
            asked_any |= t.asks > 0 || t.given > 0 || t.feedback_given > 0;
        }
        assert!(
            asked_any,
            "{strategy} never acted: the test would not see anything"
        );
    }
}

#[test]
fn mistake_correcting_only_ever_replaces_an_action_that_differs() {
    // `Strategy::decide`'s table is checked exhaustively in engine::teach (mistake never
    // advises the teacher's own action); on real runs, mistake correcting gives advice in a
    // strict subset of the steps where importance would.
    let mistake = reference_all(&experiment(irl(Strategy::Mistake, 30)), 0..40);
    let importance = reference_all(&experiment(irl(Strategy::Importance, 30)), 0..40);
    let given =
        |all: &Everything| -> u64 { all.episodes.values().map(|r| r.teaching.given as u64).sum() };
    assert!(given(&mistake) > 0);
    assert!(given(&mistake) < given(&importance));
}

#[test]
fn follow_zero_leaves_the_learning_as_without_advice() {
    // The same draws (follow < 1 draws z in both): advice given but never followed changes
    // nothing but the counts.
    for strategy in [Strategy::Early, Strategy::Random, Strategy::AskUncertain] {
        let ask_threshold = strategy.uses_ask_threshold().then_some(0.3);
        let ignored = reference_all(
            &experiment(ExperimentSpec {
                follow: Some(0.0),
                ask_threshold,
                ..irl(strategy, 20)
            }),
            0..20,
        );
        let none = reference_all(
            &experiment(ExperimentSpec {
                follow: Some(0.0),
                budget: Some(0),
                ask_threshold,
                ..irl(strategy, 20)
            }),
            0..20,
        );
        assert_eq!(ignored.tables, none.tables, "{strategy}");
        for (key, r) in &ignored.episodes {
            let n = &none.episodes[key];
            assert_eq!((r.steps, r.outcome, r.advised), (n.steps, n.outcome, 0));
        }
        let given: u32 = ignored.episodes.values().map(|r| r.teaching.given).sum();
        assert!(given > 0, "{strategy}: advice was given");
    }
}

/// Experiments that exercise every rule of phase 2: strategies with budgets that run out,
/// partial following and random bad advice, every exploration rule on every method, Advise
/// with several L, C, Ĉ, and evaluation episodes.
fn phase_two() -> Vec<(String, Experiment)> {
    let mut out = Vec::new();
    for spec in every_strategy(40) {
        let name = spec.advice.unwrap().name();
        out.push((name.to_string(), experiment(spec.clone())));
        if spec.advice != Some(Strategy::Advise) {
            out.push((
                format!("{name}, budget 60, follow 0.7, random bad advice, C 0.6"),
                experiment(ExperimentSpec {
                    budget: Some(60),
                    follow: Some(0.7),
                    bad_advice: Some(irlab::engine::BadAdvice::Random),
                    consistency: Some(0.6),
                    ..spec
                }),
            ));
        }
    }
    use irlab::engine::explore::ExplorationKind as E;
    for method in Method::ALL {
        for kind in [E::Softmax, E::Vdbe, E::VdbeSoftmax] {
            out.push((
                format!("{method}, {}", kind.name()),
                experiment(ExperimentSpec {
                    method,
                    episodes: if method == Method::Rl { 150 } else { 40 },
                    exploration: Some(kind),
                    tau: (kind == E::Softmax).then_some(0.05),
                    sigma: kind.is_vdbe().then_some(0.5),
                    ..Default::default()
                }),
            ));
        }
    }
    for (l, c, assumed) in [
        (0.5, 1.0, None),
        (0.3, 0.8, Some(0.7)),
        (0.9, 0.6, Some(1.0)),
    ] {
        for kind in [E::EGreedy, E::Softmax, E::Vdbe, E::VdbeSoftmax] {
            out.push((
                format!("advise L {l} C {c} Ĉ {assumed:?}, {}", kind.name()),
                experiment(ExperimentSpec {
                    feedback: Some(l),
                    consistency: Some(c),
                    assumed_consistency: assumed,
                    exploration: Some(kind),
                    ..irl(Strategy::Advise, 30)
                }),
            ));
        }
    }
    out.push((
        "aff with evaluation every 7 episodes".into(),
        experiment(ExperimentSpec {
            episodes: 40,
            eval_every: Some(7),
            eval_episodes: Some(3),
            ..Default::default()
        }),
    ));
    out
}

#[test]
fn every_engine_equals_the_reference_for_every_strategy_and_exploration() {
    for (name, exp) in phase_two() {
        let expected = reference_all(&exp, 0..24);
        for kernel in Kernel::available() {
            for batch in [1, 16, 23] {
                let mut got = Everything::default();
                batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..24), &mut got);
                assert!(got == expected, "{name}: {kernel:?} batch {batch}");
            }
        }
        let threads = Everything::merge(run_threads(&exp, 0..24, 3, 5, Everything::default));
        assert!(threads == expected, "{name}: 3 threads");
    }
}

/// The affordances the kernel equality tests step: the task's own (rows of 3 slots), a model
/// that affords more — 4 actions in state 0 and 7 (rows of 4) and episodes that fail — and the
/// same with 6 in state 12 (rows of 8 with −∞ beyond n).
fn row_widths() -> [(&'static str, [u8; irlab::task::ACTING_STATES]); 3] {
    let oracle = irlab::task::ORACLE_MASKS;
    let mut four = oracle;
    four[7] = 0b0111_1000;
    four[0] = 0b0110_1001;
    let mut six = four;
    six[12] = 0b1011_1101;
    [("oracle", oracle), ("four", four), ("six", six)]
}

/// Every advising strategy stepped by the kernels themselves (no fall-back to the reference):
/// unlimited and with budgets that run out mid-run, followed always or partly, worst or random
/// bad advice, constant and decaying L, ε-greedy, softmax and VDBE, rows of 3, 4 and 8 slots,
/// truncations; every kernel, several batch sizes and thread counts, bit for bit against the
/// reference.
#[test]
fn every_kernel_steps_every_advising_strategy_as_the_reference_does() {
    use irlab::engine::explore::ExplorationKind as E;
    let mut ran_out_mid_run = 0;
    for (masks_name, masks) in row_widths() {
        for spec in every_strategy(30) {
            let strategy = spec.advice.unwrap();
            if !strategy.advises() {
                continue;
            }
            let variants = [
                ("unlimited", spec.clone()),
                (
                    "budget 25, C 0.8, L decaying",
                    ExperimentSpec {
                        budget: Some(25),
                        consistency: Some(0.8),
                        decay: strategy.uses_feedback().then_some(0.9),
                        ..spec.clone()
                    },
                ),
                (
                    "budget 60, follow 0.6, random bad advice, truncated at 25",
                    ExperimentSpec {
                        budget: Some(60),
                        follow: Some(0.6),
                        bad_advice: Some(irlab::engine::BadAdvice::Random),
                        consistency: Some(0.5),
                        max_steps: 25,
                        ..spec.clone()
                    },
                ),
                (
                    "softmax τ 0.05, budget 40",
                    ExperimentSpec {
                        exploration: Some(E::Softmax),
                        tau: Some(0.05),
                        budget: Some(40),
                        ..spec.clone()
                    },
                ),
                (
                    "vdbe σ 0.5, follow 0.8, truncated at 20",
                    ExperimentSpec {
                        exploration: Some(E::Vdbe),
                        sigma: Some(0.5),
                        follow: Some(0.8),
                        max_steps: 20,
                        ..spec.clone()
                    },
                ),
            ];
            for (variant, spec) in variants {
                let name = format!("{strategy}, {masks_name}, {variant}");
                let exp = experiment_with(spec, Affordances::from_masks(masks));
                assert!(exp.batch_supported(), "{name}: stepped by the kernels");
                let expected = reference_all(&exp, 0..40);
                ran_out_mid_run += expected
                    .episodes
                    .iter()
                    .filter(|((_, e), r)| r.teaching.budget_out && e + 1 < exp.episodes)
                    .count();
                for kernel in Kernel::available() {
                    for batch in [1, 9, 16, 40] {
                        let mut got = Everything::default();
                        batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..40), &mut got);
                        assert!(got == expected, "{name}: {kernel:?} batch {batch}");
                    }
                }
                for threads in [2, 3] {
                    let parts = run_threads(&exp, 0..40, threads, 16, Everything::default);
                    let got = Everything::merge(parts);
                    assert!(got == expected, "{name}: {threads} threads");
                }
            }
        }
    }
    assert!(
        ran_out_mid_run > 100,
        "budgets ran out mid-run {ran_out_mid_run} times"
    );
}

/// Advise stepped by the kernels themselves: every exploration rule, several L, C and Ĉ
/// (Ĉ = 1 used as 1 − 10⁻⁶), decaying L, truncations, rows of 3, 4 and 8 slots; every kernel,
/// several batch sizes and thread counts, bit for bit against the reference — the labels
/// given, right and wrong in every episode and the final tables.
#[test]
fn every_kernel_steps_advise_as_the_reference_does() {
    use irlab::engine::explore::ExplorationKind as E;
    let mut labels = 0u64;
    for (masks_name, masks) in row_widths() {
        for kind in [E::EGreedy, E::Softmax, E::Vdbe, E::VdbeSoftmax] {
            for (l, c, assumed, decay, max_steps) in [
                (0.5, 1.0, None, None, 1000),
                (0.3, 0.8, Some(0.7), Some(0.9), 1000),
                (0.9, 0.6, Some(1.0), None, 20),
            ] {
                let name = format!(
                    "{masks_name}, {}, L {l} C {c} Ĉ {assumed:?} η {decay:?} max {max_steps}",
                    kind.name()
                );
                let spec = ExperimentSpec {
                    feedback: Some(l),
                    consistency: Some(c),
                    assumed_consistency: assumed,
                    decay,
                    max_steps,
                    exploration: Some(kind),
                    tau: (kind == E::Softmax).then_some(0.05),
                    sigma: kind.is_vdbe().then_some(0.5),
                    ..irl(Strategy::Advise, 30)
                };
                let exp = experiment_with(spec, Affordances::from_masks(masks));
                assert!(exp.batch_supported(), "{name}: stepped by the kernels");
                let expected = reference_all(&exp, 0..40);
                labels += expected
                    .episodes
                    .values()
                    .map(|r| r.teaching.feedback_given as u64)
                    .sum::<u64>();
                for kernel in Kernel::available() {
                    for batch in [1, 9, 16, 40] {
                        let mut got = Everything::default();
                        batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..40), &mut got);
                        assert!(got == expected, "{name}: {kernel:?} batch {batch}");
                    }
                }
                for threads in [2, 3] {
                    let parts = run_threads(&exp, 0..40, threads, 16, Everything::default);
                    let got = Everything::merge(parts);
                    assert!(got == expected, "{name}: {threads} threads");
                }
            }
        }
    }
    assert!(labels > 100_000, "{labels} labels given");
}

/// VDBE-softmax stepped by the kernels themselves: rl, aff and irl (the paper's teacher and a
/// strategy with a budget), rows of 3, 4 and 8 slots (−∞ beyond n), ε(s) starting at 1 and
/// lower, truncations, the authors' reading (failure_q) and Q-learning; every kernel, several
/// batch sizes and thread counts, bit for bit against the reference. Its softmax draw matters:
/// the same seeds under `vdbe` give other runs.
#[test]
fn every_kernel_steps_vdbe_softmax_as_the_reference_does() {
    use irlab::engine::explore::ExplorationKind as E;
    let base = ExperimentSpec {
        exploration: Some(E::VdbeSoftmax),
        sigma: Some(0.5),
        ..Default::default()
    };
    let variants = [
        (
            "rl",
            ExperimentSpec {
                method: Method::Rl,
                episodes: 120,
                ..base.clone()
            },
        ),
        (
            "aff, ε0 0.4, σ 5, truncated at 20",
            ExperimentSpec {
                episodes: 40,
                sigma: Some(5.0),
                vdbe_epsilon0: Some(0.4),
                max_steps: 20,
                ..base.clone()
            },
        ),
        (
            "aff, authors reading, q-learning",
            ExperimentSpec {
                episodes: 40,
                reading: irlab::params::Reading::Authors,
                update: Some(irlab::engine::Update::QLearning),
                ..base.clone()
            },
        ),
        (
            "irl, the paper's teacher",
            ExperimentSpec {
                consistency: Some(0.8),
                ..ExperimentSpec {
                    exploration: base.exploration,
                    sigma: base.sigma,
                    ..irl(Strategy::Random, 30)
                }
            },
        ),
        (
            "irl, mistake, budget 25, follow 0.7",
            ExperimentSpec {
                threshold: Some(0.05),
                budget: Some(25),
                follow: Some(0.7),
                ..ExperimentSpec {
                    exploration: base.exploration,
                    sigma: base.sigma,
                    ..irl(Strategy::Mistake, 30)
                }
            },
        ),
    ];
    for (masks_name, masks) in row_widths() {
        for (variant, spec) in &variants {
            let name = format!("{variant}, {masks_name}");
            let exp = experiment_with(spec.clone(), Affordances::from_masks(masks));
            assert!(exp.batch_supported(), "{name}: stepped by the kernels");
            let expected = reference_all(&exp, 0..40);
            let plain = experiment_with(
                ExperimentSpec {
                    exploration: Some(E::Vdbe),
                    ..spec.clone()
                },
                Affordances::from_masks(masks),
            );
            assert!(
                reference_all(&plain, 0..40) != expected,
                "{name}: the softmax draw changes the runs"
            );
            for kernel in Kernel::available() {
                for batch in [1, 9, 16, 40] {
                    let mut got = Everything::default();
                    batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..40), &mut got);
                    assert!(got == expected, "{name}: {kernel:?} batch {batch}");
                }
            }
            for threads in [2, 3] {
                let parts = run_threads(&exp, 0..40, threads, 16, Everything::default);
                assert!(
                    Everything::merge(parts) == expected,
                    "{name}: {threads} threads"
                );
            }
        }
    }
}

/// Evaluation episodes run by the kernels themselves (no fall-back to the reference): rl, aff
/// and irl (the paper's teacher, Advise), ε-greedy and VDBE, rows of 3, 4 and 8 slots, evaluation after every 1, 3 and 10
/// episodes (3 does not divide the 40 episodes; 10 evaluates after the last), 1 and 4 episodes
/// each, many truncations (some at an evaluation point) or few; every kernel but `avx512-v1`, several batch sizes and
/// thread counts, every record and final table bit for bit against the reference.
#[test]
fn every_kernel_runs_evaluation_episodes_as_the_reference_does() {
    use irlab::engine::explore::ExplorationKind as E;
    let [(_, oracle), four_slots, _] = row_widths();
    let (mut truncated_at_eval, mut evaluated_last, mut solved) = (0, 0, 0);
    let mut cases = vec![(Method::Rl, "oracle", oracle, None)];
    for (masks_name, masks) in [("oracle", oracle), four_slots] {
        cases.push((Method::Aff, masks_name, masks, None));
        for strategy in [Strategy::Random, Strategy::Advise] {
            cases.push((Method::Irl, masks_name, masks, Some(strategy)));
        }
    }
    for (method, masks_name, masks, strategy) in cases {
        for kind in [E::EGreedy, E::Vdbe] {
            for (every, eval_episodes) in [(1, 1), (1, 4), (3, 1), (3, 4), (10, 1), (10, 4)] {
                let spec = ExperimentSpec {
                    method,
                    episodes: 40,
                    // Truncations often (at evaluation points too), or rarely.
                    max_steps: match (method, eval_episodes) {
                        (Method::Rl, 1) => 40,
                        (Method::Rl, _) => 400,
                        (_, 1) => 14,
                        _ => 80,
                    },
                    exploration: Some(kind),
                    sigma: kind.is_vdbe().then_some(0.5),
                    eval_every: Some(every),
                    eval_episodes: Some(eval_episodes),
                    advice: strategy,
                    ..Default::default()
                };
                let name = format!(
                    "{method} {strategy:?}, {masks_name}, {}, eval every {every} × {eval_episodes}",
                    kind.name()
                );
                let exp = experiment_with(spec, Affordances::from_masks(masks));
                assert!(exp.batch_supported(), "{name}: stepped by the kernels");
                let expected = reference_all(&exp, 0..40);
                for (&(_, episode), r) in &expected.episodes {
                    let due = (episode + 1) % every == 0;
                    assert_eq!(r.eval.is_some(), due, "{name}: episode {episode}");
                    truncated_at_eval +=
                        (due && r.outcome == irlab::engine::Outcome::Truncated) as u32;
                    evaluated_last += (due && episode + 1 == exp.episodes) as u32;
                    solved += r.eval.is_some_and(|e| e.successes > 0) as u32;
                }
                let kernels = Kernel::available().into_iter();
                for kernel in kernels.filter(|&k| k != Kernel::Avx512V1) {
                    for batch in [1, 9, 16, 40] {
                        let mut got = Everything::default();
                        let queue = RangeQueue::new(0..40);
                        batch::run_with(kernel, &exp, batch, &queue, &mut got);
                        assert!(got == expected, "{name}: {kernel:?} batch {batch}");
                    }
                }
                for threads in [1, 3] {
                    let parts = run_threads(&exp, 0..40, threads, 16, Everything::default);
                    assert!(
                        Everything::merge(parts) == expected,
                        "{name}: {threads} threads"
                    );
                }
            }
        }
    }
    assert!(
        truncated_at_eval > 100,
        "{truncated_at_eval} truncations at an evaluation point"
    );
    assert!(
        evaluated_last > 100,
        "{evaluated_last} evaluations after a run's last episode"
    );
    assert!(solved > 200, "{solved} evaluations solved the task");
}

#[test]
fn evaluation_episodes_are_greedy_and_counted_per_run() {
    let exp = experiment(ExperimentSpec {
        episodes: 100,
        eval_every: Some(10),
        eval_episodes: Some(4),
        ..Default::default()
    });
    let all = reference_all(&exp, 0..10);
    for (&(_, episode), r) in &all.episodes {
        match r.eval {
            Some(e) => {
                assert_eq!((episode + 1) % 10, 0);
                assert_eq!(e.episodes, 4);
                // Greedy on a deterministic task: the four episodes are the same.
                assert_eq!(e.steps % 4, 0);
                assert_eq!(e.successes + e.failures + e.truncations, 4);
                assert!(e.steps <= 4 * 100);
            }
            None => assert_ne!((episode + 1) % 10, 0),
        }
    }
    let mut tallies = Tallies::new(exp.episodes);
    for r in 0..10 {
        reference::run(&exp, r, &mut tallies);
    }
    let rows = tallies.scan().evals;
    assert_eq!(
        rows.iter().map(|r| r.after_episode).collect::<Vec<_>>(),
        (1..=10).map(|k| 10 * k).collect::<Vec<_>>()
    );
    assert!(rows.iter().all(|r| r.runs == 10));
    // Greedy policies improve with training: early on they loop until the 100-action cap,
    // after 100 episodes of aff most solve the task.
    assert!(rows[0].success_rate < rows[9].success_rate, "{rows:?}");
    assert!(rows[9].success_rate > 0.5, "{rows:?}");
}

/// Mean over runs of the summed reward (auc_reward) and its standard error, from the run totals.
fn auc(exp: &Experiment, runs: u64) -> (f64, f64) {
    let parts = run_threads(exp, 0..runs, 2, 64, Everything::default);
    let all = Everything::merge(parts);
    mean_and_se(
        all.episodes
            .values()
            .filter_map(|r| r.run_total.map(|t| t.reward_centi as f64 / 100.0)),
    )
}

#[test]
fn with_a_budget_every_strategy_beats_no_advice_and_mistakes_are_worth_correcting() {
    // Under the authors reading (the one closer to the paper), 100 × 100 episodes;
    // differences must exceed three standard errors.
    let reading = irlab::params::Reading::Authors;
    let none = auc(
        &experiment(ExperimentSpec {
            method: Method::Aff,
            episodes: 100,
            reading,
            ..Default::default()
        }),
        100,
    );
    let with = |strategy, budget: u64, runs: u64| {
        let mut spec = every_strategy(100)
            .into_iter()
            .find(|s| s.advice == Some(strategy))
            .unwrap();
        spec.reading = reading;
        spec.ask_threshold = spec.advice.unwrap().uses_ask_threshold().then_some(0.05);
        if strategy.advises() {
            spec.budget = Some(budget);
        }
        auc(&experiment(spec), runs)
    };
    let sigmas = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0) / (a.1.powi(2) + b.1.powi(2)).sqrt();
    for strategy in Strategy::ALL {
        let s = with(strategy, 100, 100);
        assert!(
            sigmas(s, none) > 3.0,
            "{strategy} {s:?} vs no advice {none:?}"
        );
    }
    // Torrey & Taylor's ordering needs a budget that is short of what the first episodes use:
    // a budget of 100 is spent within the first few episodes by every strategy, and there
    // mistake correcting and importance advising are within noise of advising early.
    for strategy in [Strategy::Mistake, Strategy::Importance] {
        let s = with(strategy, 100, 100);
        let early = with(Strategy::Early, 100, 100);
        assert!(
            sigmas(s, early).abs() < 3.0,
            "{strategy} {s:?} vs early {early:?}"
        );
    }
    // With a budget of 25 (300 runs), correcting mistakes beats advising early.
    let mistake = with(Strategy::Mistake, 25, 300);
    let early = with(Strategy::Early, 25, 300);
    assert!(
        sigmas(mistake, early) > 3.0,
        "mistake {mistake:?} vs early {early:?}"
    );
}

#[test]
fn softmax_near_zero_temperature_is_greedy() {
    let cold = experiment(ExperimentSpec {
        exploration: Some(irlab::engine::explore::ExplorationKind::Softmax),
        tau: Some(1e-30),
        episodes: 30,
        ..Default::default()
    });
    let greedy = experiment(ExperimentSpec {
        epsilon: 0.0,
        episodes: 30,
        ..Default::default()
    });
    let (a, b) = (reference_all(&cold, 0..50), reference_all(&greedy, 0..50));
    // Ties between two allowed values are the only difference (softmax splits them, greedy
    // takes the lowest code); they are rare, so nearly every episode is the same.
    let same = a
        .episodes
        .iter()
        .filter(|(k, r)| b.episodes[k].steps == r.steps)
        .count();
    assert!(
        same * 100 >= a.episodes.len() * 95,
        "{same} of {}",
        a.episodes.len()
    );
    let (ma, sa) = a.mean_steps(1, 30);
    let (mb, sb) = b.mean_steps(1, 30);
    assert!(
        (ma - mb).abs() <= 3.0 * (sa.powi(2) + sb.powi(2)).sqrt(),
        "{ma} vs {mb}"
    );
}

#[test]
fn vdbe_mean_epsilon_over_visited_states_falls_during_training() {
    let exp = experiment(ExperimentSpec {
        exploration: Some(irlab::engine::explore::ExplorationKind::Vdbe),
        episodes: 100,
        ..Default::default()
    });
    let mut early = Vec::new();
    let mut late = Vec::new();
    for run in 0..50 {
        let mut sink = Everything::default();
        reference::run_traced(&exp, run, &mut sink, &mut |s: Step| {
            if s.episode < 5 {
                early.push(s.epsilon as f64);
            } else if s.episode >= 90 {
                late.push(s.epsilon as f64);
            }
        });
    }
    let (e, es) = mean_and_se(early.into_iter());
    let (l, ls) = mean_and_se(late.into_iter());
    assert!(
        l + 3.0 * (es.powi(2) + ls.powi(2)).sqrt() < e,
        "ε: early {e} ± {es}, late {l} ± {ls}"
    );
}

#[test]
fn advise_with_a_consistent_teacher_needs_fewer_actions_than_aff_early() {
    let aff = Everything::merge(run_threads(
        &experiment(ExperimentSpec {
            episodes: 10,
            ..Default::default()
        }),
        0..100,
        2,
        64,
        Everything::default,
    ))
    .mean_steps(1, 10);
    let advise = Everything::merge(run_threads(
        &experiment(ExperimentSpec {
            feedback: Some(0.5),
            consistency: Some(1.0),
            ..irl(Strategy::Advise, 10)
        }),
        0..100,
        2,
        64,
        Everything::default,
    ))
    .mean_steps(1, 10);
    assert!(
        advise.0 + 3.0 * (advise.1.powi(2) + aff.1.powi(2)).sqrt() < aff.0,
        "advise {advise:?} vs aff {aff:?}"
    );
}
