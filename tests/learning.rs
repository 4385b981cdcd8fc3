//! Statistical behaviour of the three methods (SPEC.md §4), 100 runs with fixed seeds. Each
//! comparison must hold by at least three standard errors, so it is not a coin flip.

use crate::common::{Everything, experiment, mean_and_se};
use irlab::engine::parallel::run_threads;
use irlab::engine::{Experiment, Method, Outcome};
use irlab::params::{ExperimentSpec, Reading};

fn run(exp: &Experiment) -> Everything {
    Everything::merge(run_threads(exp, 0..100, 2, 64, Everything::default))
}

fn spec(method: Method, episodes: u32) -> ExperimentSpec {
    ExperimentSpec {
        method,
        episodes,
        ..Default::default()
    }
}

#[test]
fn aff_never_fails_and_learns_a_short_policy_within_100_episodes() {
    let all = run(&experiment(spec(Method::Aff, 100)));
    assert!(all.episodes.values().all(|r| r.outcome == Outcome::Success));
    let (mean, se) = all.mean_steps(91, 100);
    assert!(mean + 3.0 * se < 25.0, "episodes 91-100: {mean} ± {se}");
    assert!(mean >= 15.0);
}

#[test]
fn rl_succeeds_less_often_than_aff_late_in_learning() {
    let success_rate = |all: &Everything| {
        let per_run = (0..100u64).map(|run| {
            (900..1000)
                .filter(|&ep| all.episodes[&(run, ep)].outcome == Outcome::Success)
                .count() as f64
                / 100.0
        });
        mean_and_se(per_run)
    };
    let (rl, rl_se) = success_rate(&run(&experiment(spec(Method::Rl, 1000))));
    let (aff, aff_se) = success_rate(&run(&experiment(spec(Method::Aff, 1000))));
    assert!(
        rl + 3.0 * (rl_se.powi(2) + aff_se.powi(2)).sqrt() < aff,
        "success over episodes 901-1000: rl {rl} ± {rl_se}, aff {aff} ± {aff_se}"
    );
}

#[test]
fn a_consistent_trainer_speeds_learning_and_an_inconsistent_one_slows_it() {
    let aff = run(&experiment(spec(Method::Aff, 10))).mean_steps(1, 10);
    let irl = |c: f64| {
        run(&experiment(ExperimentSpec {
            feedback: Some(0.5),
            consistency: Some(c),
            ..spec(Method::Irl, 10)
        }))
        .mean_steps(1, 10)
    };
    let good = irl(1.0);
    let bad = irl(0.1);
    let apart = |a: (f64, f64), b: (f64, f64)| a.0 + 3.0 * (a.1.powi(2) + b.1.powi(2)).sqrt() < b.0;
    assert!(apart(good, aff), "L 0.5 C 1 {good:?} vs aff {aff:?}");
    assert!(apart(aff, bad), "aff {aff:?} vs L 0.5 C 0.1 {bad:?}");
}

/// The authors reading (SPEC.md §2b) reproduces the paper's curves: rl succeeds about a third
/// of the time over episodes 901–1000 (far more than under the text reading) and aff's first
/// episode takes about 100 actions (about 570 under the text reading).
#[test]
fn the_authors_reading_learns_like_the_papers_curves() {
    let success_rate = |all: &Everything| {
        let per_run = (0..100u64).map(|run| {
            (900..1000)
                .filter(|&ep| all.episodes[&(run, ep)].outcome == Outcome::Success)
                .count() as f64
                / 100.0
        });
        mean_and_se(per_run)
    };
    let rl = |reading| {
        run(&experiment(ExperimentSpec {
            reading,
            ..spec(Method::Rl, 1000)
        }))
    };
    let (authors, authors_se) = success_rate(&rl(Reading::Authors));
    let (text, text_se) = success_rate(&rl(Reading::Text));
    assert!(
        text + 3.0 * (text_se.powi(2) + authors_se.powi(2)).sqrt() < authors,
        "rl success over episodes 901-1000: authors {authors} ± {authors_se}, text {text} ± {text_se}"
    );
    assert!(
        (0.20..=0.45).contains(&authors),
        "authors reading: rl success {authors}"
    );
    let first_episode = |reading| {
        run(&experiment(ExperimentSpec {
            reading,
            ..spec(Method::Aff, 1)
        }))
        .mean_steps(1, 1)
    };
    let (authors, se) = first_episode(Reading::Authors);
    assert!(
        (authors - 100.0).abs() < 3.0 * se + 15.0,
        "authors reading: aff episode 1 takes {authors} ± {se} actions"
    );
    let (text, text_se) = first_episode(Reading::Text);
    assert!(
        authors + 3.0 * (se.powi(2) + text_se.powi(2)).sqrt() < text,
        "aff episode 1: authors {authors} ± {se}, text {text} ± {text_se}"
    );
}
