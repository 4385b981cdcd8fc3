//! The batch engine against the scalar reference, and the seeding guarantees.

use crate::common::{Everything, experiment, experiment_with};
use irlab::affordances::Affordances;
use irlab::engine::batch;
use irlab::engine::kernel::Kernel;
use irlab::engine::parallel::{RangeQueue, run_threads};
use irlab::engine::{Experiment, Method, Update, reference};
use irlab::params::{ExperimentSpec, Reading};
use irlab::results::Tallies;
use irlab::task::ORACLE_MASKS;

fn reference_all(exp: &Experiment, runs: std::ops::Range<u64>) -> Everything {
    let mut all = Everything::default();
    for run in runs {
        reference::run(exp, run, &mut all);
    }
    all
}

fn batch_all(
    exp: &Experiment,
    runs: std::ops::Range<u64>,
    threads: usize,
    batch: usize,
) -> Everything {
    Everything::merge(run_threads(exp, runs, threads, batch, Everything::default))
}

fn experiments() -> Vec<(&'static str, Experiment)> {
    // Affordances that forbid a correct action in a few states make dead ends and unsolvable
    // episodes, which end as truncated: the engines must agree there too.
    let mut crippled = ORACLE_MASKS;
    crippled[17] = 0;
    crippled[3] &= !(1 << 6);
    // A model that affords failing actions too: 4 actions in one state (rows of 4 slots), 6 in
    // another (rows of 8 with −∞ beyond n), and episodes that fail.
    let mut four = ORACLE_MASKS;
    four[7] = 0b0111_1000;
    four[0] = 0b0110_1001;
    let mut six = four;
    six[12] = 0b1011_1101;
    vec![
        (
            "rl",
            experiment(ExperimentSpec {
                method: Method::Rl,
                episodes: 400,
                ..Default::default()
            }),
        ),
        (
            "aff",
            experiment(ExperimentSpec {
                method: Method::Aff,
                episodes: 150,
                seed: 9,
                ..Default::default()
            }),
        ),
        (
            "irl",
            experiment(ExperimentSpec {
                method: Method::Irl,
                episodes: 100,
                feedback: Some(0.5),
                consistency: Some(0.7),
                decay: Some(0.95),
                ..Default::default()
            }),
        ),
        (
            "aff, truncated at 40 steps, high learning rate",
            experiment(ExperimentSpec {
                method: Method::Aff,
                episodes: 60,
                max_steps: 40,
                alpha: 0.9,
                epsilon: 0.3,
                ..Default::default()
            }),
        ),
        (
            "irl with dead ends",
            experiment_with(
                ExperimentSpec {
                    method: Method::Irl,
                    episodes: 60,
                    max_steps: 500,
                    consistency: Some(0.3),
                    ..Default::default()
                },
                Affordances::from_masks(crippled),
            ),
        ),
        (
            "rl, authors reading (fails are frequent: Q := -0.1)",
            experiment(ExperimentSpec {
                method: Method::Rl,
                episodes: 300,
                reading: Reading::Authors,
                ..Default::default()
            }),
        ),
        (
            "irl, authors reading, dead ends",
            experiment_with(
                ExperimentSpec {
                    method: Method::Irl,
                    episodes: 60,
                    max_steps: 300,
                    reading: Reading::Authors,
                    consistency: Some(0.4),
                    ..Default::default()
                },
                Affordances::from_masks(crippled),
            ),
        ),
        (
            "rl, Q-learning, Q0 in [0, 0.5), failure sets 0.25",
            experiment(ExperimentSpec {
                method: Method::Rl,
                episodes: 200,
                update: Some(Update::QLearning),
                q_init_max: Some(0.5),
                failure_q: Some(0.25),
                ..Default::default()
            }),
        ),
        (
            "aff, Q-learning, authors reading, truncated at 30 steps",
            experiment(ExperimentSpec {
                method: Method::Aff,
                episodes: 80,
                max_steps: 30,
                epsilon: 0.4,
                reading: Reading::Authors,
                update: Some(Update::QLearning),
                ..Default::default()
            }),
        ),
        (
            "aff, rows of 4 slots, failing actions afforded",
            experiment_with(
                ExperimentSpec {
                    method: Method::Aff,
                    episodes: 70,
                    epsilon: 0.2,
                    ..Default::default()
                },
                Affordances::from_masks(four),
            ),
        ),
        (
            "irl, rows of 8 slots with unused ones, Q-learning, failure sets 0.3",
            experiment_with(
                ExperimentSpec {
                    method: Method::Irl,
                    episodes: 50,
                    update: Some(Update::QLearning),
                    failure_q: Some(0.3),
                    feedback: Some(0.3),
                    consistency: Some(0.6),
                    decay: Some(0.97),
                    ..Default::default()
                },
                Affordances::from_masks(six),
            ),
        ),
        (
            "aff, never exploring, 33 episodes",
            experiment(ExperimentSpec {
                method: Method::Aff,
                episodes: 33,
                epsilon: 0.0,
                ..Default::default()
            }),
        ),
        (
            "rl, always exploring, truncated at 32 steps",
            experiment(ExperimentSpec {
                method: Method::Rl,
                episodes: 45,
                epsilon: 1.0,
                max_steps: 32,
                ..Default::default()
            }),
        ),
        (
            "irl, always asked, never consistent",
            experiment(ExperimentSpec {
                method: Method::Irl,
                episodes: 40,
                feedback: Some(1.0),
                consistency: Some(0.0),
                max_steps: 200,
                ..Default::default()
            }),
        ),
        (
            "irl, never asked, truncated at 33 steps",
            experiment(ExperimentSpec {
                method: Method::Irl,
                episodes: 40,
                feedback: Some(0.0),
                max_steps: 33,
                ..Default::default()
            }),
        ),
        (
            "irl, Q-learning, fading advice",
            experiment(ExperimentSpec {
                method: Method::Irl,
                episodes: 60,
                update: Some(Update::QLearning),
                feedback: Some(0.7),
                decay: Some(0.9),
                consistency: Some(0.8),
                ..Default::default()
            }),
        ),
    ]
}

#[test]
fn batch_engine_equals_the_reference_bit_for_bit() {
    for (name, exp) in experiments() {
        let expected = reference_all(&exp, 0..40);
        assert_eq!(expected.episodes.len(), 40 * exp.episodes as usize);
        for (threads, batch) in [(1, 1), (1, 5), (1, 64), (2, 3), (3, 17)] {
            let got = batch_all(&exp, 0..40, threads, batch);
            assert!(
                got == expected,
                "{name}: batch engine ({threads} threads, batch {batch}) differs from the reference"
            );
        }
    }
}

#[test]
fn every_kernel_this_processor_has_equals_the_reference_bit_for_bit() {
    let kernels = Kernel::available();
    assert!(kernels.contains(&Kernel::Portable));
    for (name, exp) in experiments() {
        let expected = reference_all(&exp, 0..40);
        for &kernel in &kernels {
            // One chunk, around the 8- and 16-lane chunks and the groups of two, more lanes
            // than runs.
            for batch in [1, 7, 8, 15, 16, 17, 31, 32, 33, 48, 64] {
                let mut got = Everything::default();
                batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..40), &mut got);
                assert!(
                    got == expected,
                    "{name}: kernel {kernel:?} with batch {batch} differs from the reference"
                );
            }
        }
    }
}

#[test]
fn truncation_after_any_number_of_steps_and_few_runs_agree() {
    // max_steps from 1 (every action truncates) past two blocks of draws: truncations land at
    // every position of a block, and the next episode's fresh draws shift the lane's stream.
    for max_steps in (1..=40).chain([63, 64, 65]) {
        let exp = experiment(ExperimentSpec {
            method: if max_steps % 2 == 0 {
                Method::Aff
            } else {
                Method::Irl
            },
            episodes: 12,
            max_steps,
            epsilon: 0.3,
            ..Default::default()
        });
        for runs in [1u64, 3, 20] {
            let expected = reference_all(&exp, 0..runs);
            for kernel in Kernel::available() {
                for batch in [1, 16, 32] {
                    let mut got = Everything::default();
                    batch::run_with(kernel, &exp, batch, &RangeQueue::new(0..runs), &mut got);
                    assert!(
                        got == expected,
                        "max_steps {max_steps}, {runs} runs: {kernel:?} with batch {batch} differs"
                    );
                }
            }
        }
    }
}

#[test]
fn the_special_cases_are_exercised() {
    let exps = experiments();
    let all = reference_all(&exps[3].1, 0..24);
    assert!(
        all.episodes
            .values()
            .any(|r| r.outcome == irlab::engine::Outcome::Truncated && r.steps == 40)
    );
    let all = reference_all(&exps[4].1, 0..24);
    assert!(
        all.episodes
            .values()
            .any(|r| r.outcome == irlab::engine::Outcome::Truncated && r.steps < 500),
        "no episode ended in a dead end"
    );
    assert!(all.episodes.values().any(|r| r.advised > 0));
    // The failure rule is exercised: rl under the authors reading fails often.
    let all = reference_all(&exps[5].1, 0..8);
    assert!(
        all.episodes
            .values()
            .any(|r| r.outcome == irlab::engine::Outcome::Failure)
    );
    // Afforded failing actions fail; wide rows are wide.
    let find = |prefix: &str| exps.iter().find(|(n, _)| n.starts_with(prefix)).unwrap();
    for prefix in ["aff, rows of 4", "irl, rows of 8"] {
        let (_, exp) = find(prefix);
        let all = reference_all(exp, 0..8);
        assert!(
            all.episodes
                .values()
                .any(|r| r.outcome == irlab::engine::Outcome::Failure),
            "{prefix}: no failure"
        );
    }
    let widest = |exp: &Experiment| (0..45u8).map(|s| exp.choice_mask(s).count_ones()).max();
    assert_eq!(widest(&find("aff, rows of 4").1), Some(4));
    assert_eq!(widest(&find("irl, rows of 8").1), Some(6));
    // Advice at its edges: always asked gives advice at every non-first action.
    let (_, exp) = find("irl, always asked");
    let all = reference_all(exp, 0..4);
    assert!(
        all.episodes
            .values()
            .all(|r| r.advised + 1 == r.steps || r.steps == 200)
    );
    let (_, exp) = find("irl, never asked");
    assert!(
        reference_all(exp, 0..4)
            .episodes
            .values()
            .all(|r| r.advised == 0)
    );
}

#[test]
fn the_rules_change_the_runs_and_text_reading_is_todays_engine() {
    let rl = |spec: ExperimentSpec| reference_all(&experiment(spec), 0..8);
    let base = ExperimentSpec {
        method: Method::Rl,
        episodes: 50,
        ..Default::default()
    };
    let text = rl(base.clone());
    let explicit = rl(ExperimentSpec {
        q_init_max: Some(1.0),
        update: Some(Update::Sarsa),
        ..base.clone()
    });
    assert!(
        text == explicit,
        "q_init_max = 1 and SARSA are the text reading"
    );
    for other in [
        ExperimentSpec {
            reading: Reading::Authors,
            ..base.clone()
        },
        ExperimentSpec {
            update: Some(Update::QLearning),
            ..base.clone()
        },
        ExperimentSpec {
            failure_q: Some(-0.1),
            ..base.clone()
        },
    ] {
        assert!(rl(other.clone()) != text, "{other:?} changes nothing");
    }
    // Q starts in [0, q_init_max): after one episode, the pairs never tried keep their value.
    let mut q0 = Everything::default();
    reference::run(
        &experiment(ExperimentSpec {
            episodes: 1,
            q_init_max: Some(0.01),
            ..base
        }),
        0,
        &mut q0,
    );
    let table = &q0.tables[&0];
    assert!(table.iter().filter(|&&v| (0.0..0.01).contains(&v)).count() > 300);
}

#[test]
fn a_run_depends_only_on_seed_and_run_index() {
    let exp = experiment(ExperimentSpec {
        method: Method::Irl,
        episodes: 20,
        consistency: Some(0.6),
        ..Default::default()
    });
    let big = batch_all(&exp, 0..1000, 2, 64);
    let small = batch_all(&exp, 0..100, 1, 7);
    for (&(run, ep), rec) in &small.episodes {
        assert_eq!(big.episodes[&(run, ep)], *rec, "run {run} episode {ep}");
    }
    let middle = batch_all(&exp, 40..60, 3, 2);
    for (&(run, ep), rec) in &middle.episodes {
        assert_eq!(big.episodes[&(run, ep)], *rec);
    }
    let other_seed = experiment(ExperimentSpec {
        seed: 2,
        method: Method::Irl,
        episodes: 20,
        consistency: Some(0.6),
        ..Default::default()
    });
    assert_ne!(
        batch_all(&other_seed, 0..100, 1, 7).episodes,
        small.episodes
    );
}

#[test]
fn tallies_do_not_depend_on_threads_or_batch_size() {
    let exp = experiment(ExperimentSpec {
        method: Method::Rl,
        episodes: 200,
        ..Default::default()
    });
    let tally = |threads, batch| {
        let mut all = Tallies::new(exp.episodes);
        for part in run_threads(&exp, 0..300, threads, batch, || Tallies::new(exp.episodes)) {
            all.merge(&part);
        }
        all
    };
    let one = tally(1, 64);
    assert_eq!(one, tally(2, 5));
    assert_eq!(one, tally(3, 300));
}

mod external {
    use super::reference_all;
    use crate::common::{Everything, experiment, trainer};
    use irlab::advice::TrainerAdvisor;
    use irlab::engine::Method;
    use irlab::engine::external::{self, AdviceChannel, ExternalAdvice, Stopped};
    use irlab::engine::parallel::RangeQueue;
    use irlab::params::ExperimentSpec;
    use irlab_schemas::advice::{AdviceAnswer, AdviceQuery};
    use std::time::{Duration, Instant};

    /// An advisor in the same process: answers like the built-in one, after `delay` collects.
    struct Local {
        advisor: TrainerAdvisor,
        delay: usize,
        held: Vec<(usize, AdviceAnswer)>,
        wrong_first: bool,
        silent: bool,
    }

    impl Local {
        fn new(delay: usize) -> Local {
            Local::of(trainer(), delay)
        }

        fn of(teacher: &irlab::trainer::Trainer, delay: usize) -> Local {
            Local {
                advisor: TrainerAdvisor::new(teacher.q(), 1.0, 0),
                delay,
                held: Vec::new(),
                wrong_first: false,
                silent: false,
            }
        }
    }

    impl AdviceChannel for Local {
        fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
            for q in queries {
                if self.wrong_first {
                    // An action the state does not afford: must be refused.
                    let bad = (0..8).find(|a| q.afforded >> a & 1 == 0).unwrap_or(200);
                    self.held.push((0, AdviceAnswer::new(q.id, bad)));
                }
                if !self.silent {
                    self.held.push((self.delay, self.advisor.answer(q)));
                }
            }
            true
        }
        fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, _abandoned: &mut Vec<u64>) {
            for (wait, a) in &mut self.held {
                if *wait == 0 {
                    answers.push(*a);
                }
            }
            self.held.retain(|(w, _)| *w > 0);
            for (wait, _) in &mut self.held {
                *wait -= 1;
            }
        }
        fn forget(&mut self, _ids: &[u64]) {}
        fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
            if self.silent {
                std::thread::sleep(until.saturating_duration_since(Instant::now()));
            }
            Ok(())
        }
    }

    fn irl(consistency: f64) -> irlab::engine::Experiment {
        experiment(ExperimentSpec {
            method: Method::Irl,
            episodes: 30,
            consistency: Some(consistency),
            decay: Some(0.97),
            ..Default::default()
        })
    }

    /// Under the authors reading with Q-learning's target: the other rules of every engine.
    fn irl_authors() -> irlab::engine::Experiment {
        experiment(ExperimentSpec {
            method: Method::Irl,
            episodes: 30,
            reading: irlab::params::Reading::Authors,
            update: Some(irlab::engine::Update::QLearning),
            ..Default::default()
        })
    }

    fn run_external(channel: &mut Local, batch: usize, timeout: Duration) -> Everything {
        run_external_of(irl(1.0), channel, batch, timeout)
    }

    fn run_external_of(
        exp: irlab::engine::Experiment,
        channel: &mut Local,
        batch: usize,
        timeout: Duration,
    ) -> Everything {
        let mut external_exp = exp.clone();
        external_exp.advice.as_mut().unwrap().policy = None;
        let mut all = Everything::default();
        external::run(
            &external_exp,
            batch,
            &RangeQueue::new(0..24),
            &mut all,
            channel,
            &ExternalAdvice { timeout, point: 0 },
        )
        .unwrap();
        all
    }

    #[test]
    fn an_external_advisor_answering_like_the_builtin_one_gives_the_same_bits() {
        let expected = reference_all(&irl(1.0), 0..24);
        for (delay, batch) in [(0, 1), (0, 7), (3, 16), (9, 64)] {
            let got = run_external(&mut Local::new(delay), batch, Duration::from_secs(3600));
            assert!(got == expected, "delay {delay}, batch {batch}");
        }
        let expected = reference_all(&irl_authors(), 0..24);
        for (delay, batch) in [(0, 3), (2, 64)] {
            let got = run_external_of(
                irl_authors(),
                &mut Local::of(crate::common::authors_trainer(), delay),
                batch,
                Duration::from_secs(3600),
            );
            assert!(
                got == expected,
                "authors reading: delay {delay}, batch {batch}"
            );
        }
    }

    /// The built-in teacher's strategy as an external advisor with C = 1: what `irlab advisor
    /// --advice STRATEGY --budget N --threshold t` does.
    fn teacher_of(exp: &irlab::engine::Experiment, threshold: f64) -> Local {
        let advice = exp.advice.as_ref().unwrap();
        let mut local = Local::new(1);
        local.advisor = TrainerAdvisor::with_strategy(
            trainer().q(),
            1.0,
            0,
            advice.strategy,
            advice.budget,
            threshold,
        );
        local
    }

    /// A record without the external traffic counts (asked, answered, …), which the built-in
    /// teacher does not have.
    fn without_traffic(mut all: Everything) -> Everything {
        for r in all.episodes.values_mut() {
            r.advice = Default::default();
        }
        all
    }

    #[test]
    fn the_student_side_of_every_strategy_and_exploration_gives_the_reference_bits() {
        use irlab::engine::Strategy;
        use irlab::engine::explore::ExplorationKind as E;
        let threshold = 0.1;
        let mut cases = Vec::new();
        for strategy in Strategy::ALL {
            for kind in E::ALL {
                let advise = strategy == Strategy::Advise;
                let spec = ExperimentSpec {
                    method: Method::Irl,
                    episodes: 30,
                    advice: Some(strategy),
                    exploration: Some(kind),
                    feedback: strategy.uses_feedback().then_some(0.4),
                    consistency: Some(1.0),
                    threshold: strategy.uses_threshold().then_some(threshold),
                    ask_threshold: strategy.uses_ask_threshold().then_some(0.2),
                    assumed_consistency: advise.then_some(0.8),
                    tau: (kind == E::Softmax).then_some(0.1),
                    sigma: kind.is_vdbe().then_some(0.5),
                    eval_every: Some(9),
                    ..Default::default()
                };
                cases.push((format!("{strategy}, {}", kind.name()), spec.clone()));
                // A budget that runs out mid-run, and advice not always followed (except for
                // predictive, whose external teacher counts its own advice as executed: it
                // cannot see that the student did not follow it).
                if !advise && kind == E::EGreedy {
                    let follow = (strategy != Strategy::Predictive).then_some(0.6);
                    cases.push((
                        format!("{strategy}, budget 40, follow {follow:?}"),
                        ExperimentSpec {
                            budget: Some(40),
                            follow,
                            ..spec
                        },
                    ));
                }
            }
        }
        for (name, spec) in cases {
            let exp = experiment(spec);
            let expected = reference_all(&exp, 0..24);
            for batch in [1, 9] {
                let mut channel = teacher_of(&exp, threshold);
                let got =
                    run_external_of(exp.clone(), &mut channel, batch, Duration::from_secs(3600));
                let asked: u32 = got.episodes.values().map(|r| r.advice.asked).sum();
                let answered: u32 = got.episodes.values().map(|r| r.advice.answered).sum();
                assert_eq!(
                    asked, answered,
                    "{name}: every question is answered in time"
                );
                assert!(asked > 0, "{name}: questions were asked");
                assert!(
                    without_traffic(got) == without_traffic(expected.clone()),
                    "{name}, batch {batch}"
                );
            }
        }
    }

    #[test]
    fn wrong_answers_are_refused_and_silence_times_out() {
        let mut wrong = Local::new(1);
        wrong.wrong_first = true;
        let got = run_external(&mut wrong, 16, Duration::from_secs(3600));
        let expected = reference_all(&irl(1.0), 0..24);
        // Refused answers are counted and never executed: the bits are otherwise the builtin's.
        let rejected: u32 = got.episodes.values().map(|r| r.advice.rejected).sum();
        let asked: u32 = got.episodes.values().map(|r| r.advice.asked).sum();
        assert!(rejected > 0 && rejected <= asked);
        for (key, r) in &got.episodes {
            let e = expected.episodes[key];
            assert_eq!(
                (r.steps, r.outcome, r.advised),
                (e.steps, e.outcome, e.advised)
            );
        }

        let mut silent = Local::new(0);
        silent.silent = true;
        let got = run_external(&mut silent, 16, Duration::ZERO);
        for r in got.episodes.values() {
            assert_eq!(r.advised, 0);
            assert_eq!(r.advice.answered, 0);
            assert_eq!(r.advice.timed_out, r.advice.asked);
        }
        assert!(got.episodes.values().any(|r| r.advice.asked > 0));
    }
}
