//! Learned affordances: the default network learns the task, agents using it never fail, and
//! what a wrong model does shows in the results.

use crate::common::{Everything, assert_refused, experiment_with, irlab, irlab_command, stderr};
use irlab::affordances::Affordances;
use irlab::engine::parallel::run_threads;
use irlab::engine::{Method, Outcome};
use irlab::learned::{self, Collection, DataSet};
use irlab::mlp::lm::Stop;
use irlab::mlp::{Encoding, Model, TrainConfig};
use irlab::params::ExperimentSpec;
use irlab::task::{NEXT, ORACLE_MASKS};
use std::fs;

#[test]
fn the_default_model_fits_every_training_pair_and_aff_with_it_never_fails() {
    let data = DataSet::collect(&Collection::default());
    let (model, report) = learned::train(&data, &TrainConfig::default()).unwrap();
    let acc = learned::accuracy(&model, &data);
    assert_eq!(acc.training_correct, acc.training_total);
    assert_eq!(acc.training_total, data.coverage());
    assert!(report.iterations() > 0);

    let exp = experiment_with(
        ExperimentSpec {
            method: Method::Aff,
            episodes: 100,
            ..Default::default()
        },
        model.affordances(),
    );
    let all = Everything::merge(run_threads(&exp, 0..100, 2, 64, Everything::default));
    assert_eq!(all.episodes.len(), 100 * 100);
    let failed = all
        .episodes
        .values()
        .filter(|r| r.outcome != Outcome::Success)
        .count();
    assert_eq!(
        failed, 0,
        "episodes that did not succeed with the learned affordances"
    );
}

#[test]
fn run_trains_the_default_model_once_and_then_reuses_it() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let detail = |name: &str| {
        let out = dir.path().join(name);
        let o = irlab_command()
            .env("IRLAB_CACHE_DIR", &cache)
            .args([
                "run",
                "--method",
                "aff",
                "--runs",
                "3",
                "--episodes",
                "5",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let manifest: toml::Table = fs::read_to_string(out.join("run.toml"))
            .unwrap()
            .parse()
            .unwrap();
        let a = &manifest["affordances"];
        assert_eq!(a["source"].as_str(), Some("learned"));
        (
            a["detail"].as_str().unwrap().to_string(),
            a["checksum"].as_str().unwrap().to_string(),
        )
    };
    let (first, sum1) = detail("first");
    let (second, sum2) = detail("second");
    assert!(first.contains("trained now"), "{first}");
    assert!(second.contains("from the cache"), "{second}");
    assert_eq!(sum1, sum2);
    assert_eq!(fs::read_dir(&cache).unwrap().count(), 1);
}

#[test]
fn damaged_model_files_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.model");
    let o = irlab(&["train-affordances", "--out", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    for line in [
        "coverage:",
        "accuracy on the training pairs: 360/360 (100.0 %)",
        "iteration",
    ] {
        assert!(report.contains(line), "{report}");
    }
    let bytes = fs::read(&good).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated", bytes[..bytes.len() - 9].to_vec(), "truncated"),
        (
            "corrupted",
            {
                let mut b = bytes.clone();
                b[100] ^= 4;
                b
            },
            "corrupted",
        ),
        (
            "version",
            {
                let mut b = bytes.clone();
                b[8] = 7;
                b
            },
            "version 7",
        ),
        (
            "trainer",
            fs::read(dir.path().join("good.model"))
                .map(|mut b| {
                    b[..8].copy_from_slice(b"IRLTRNR\0");
                    b
                })
                .unwrap(),
            "not an irlab affordance model file",
        ),
    ];
    for (name, image, expected) in cases {
        let path = dir.path().join(format!("{name}.model"));
        fs::write(&path, image).unwrap();
        let out = dir.path().join(format!("out-{name}"));
        assert_refused(
            &[
                "run",
                "--method",
                "aff",
                "--runs",
                "2",
                "--episodes",
                "2",
                "--affordances",
                path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            &[expected],
        );
    }
    assert_refused(
        &[
            "run",
            "--method",
            "rl",
            "--affordances",
            "oracle",
            "--out",
            dir.path().join("rl").to_str().unwrap(),
        ],
        &["applies only to --method aff and irl"],
    );
}

#[test]
fn a_model_trained_on_too_little_data_makes_agents_fail_or_stall_visibly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("little.data");
    let model = dir.path().join("little.model");
    let o = irlab(&[
        "collect-affordances",
        "--runs",
        "1",
        "--episodes",
        "100",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = irlab(&[
        "train-affordances",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(report.contains("accuracy on the unseen pairs:"), "{report}");

    let out = dir.path().join("run");
    let o = irlab(&[
        "run",
        "--method",
        "aff",
        "--runs",
        "20",
        "--episodes",
        "50",
        "--max-steps",
        "2000",
        "--affordances",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("disagrees with the task"),
        "{}",
        stderr(&o)
    );
    let mut rows = csv::Reader::from_path(out.join("episodes.csv")).unwrap();
    let mut not_success = 0.0;
    for row in rows.deserialize::<irlab_schemas::rows::EpisodeRow>() {
        let row = row.unwrap();
        not_success += row.failure_rate + row.truncated_rate;
        assert_eq!(
            row.success_rate + row.failure_rate + row.truncated_rate,
            1.0
        );
    }
    assert!(
        not_success > 0.0,
        "a wrong model left no trace in the results"
    );
}

/// A seed whose first restart starts from Nguyen–Widrow seed 39 (`attempt_seed(1)` = 39): its
/// own first attempt ends with pairs wrong after 600 iterations, and seed 39's ends them with every
/// pair exact (its error still above the target). A training that needs a restart and keeps an
/// attempt that is exact at its limit, short enough for a test.
const SCALED_RESTART_SEED: u64 = 14_091_150_898_229_973_804;

#[test]
fn a_scaled_model_trained_with_restarts_reproduces_the_task_on_every_observed_pair() {
    let data = DataSet::collect(&Collection::default());
    let config = TrainConfig {
        seed: SCALED_RESTART_SEED,
        max_iterations: 600,
        ..TrainConfig::for_encoding(Encoding::Scaled)
    };
    assert_eq!(config.attempt_seed(1), 39);
    let (model, report) = learned::train(&data, &config).unwrap();
    let stops: Vec<_> = report
        .attempts
        .iter()
        .map(|a| (a.lm.stop, a.wrong_pairs))
        .collect();
    assert_eq!(report.restarts(), 1, "{stops:?}");
    assert_eq!(report.attempts[0].lm.stop, Stop::IterationLimit);
    assert!(report.attempts[0].wrong_pairs > 0, "{stops:?}");
    // Kept although its error is above the target: every pair is exact.
    assert_eq!(report.stop(), Stop::IterationLimit);
    assert_eq!(report.last().wrong_pairs, 0);
    assert!(report.final_mse() >= config.target_mse);
    assert_eq!(model.encoding(), Encoding::Scaled);

    // Every observed pair, and the default data observes all 360: the task itself.
    assert_eq!(data.coverage(), 360);
    assert_eq!(model.network().wrong_pairs(&data.samples), 0);
    let acc = learned::accuracy(&model, &data);
    assert_eq!((acc.training_correct, acc.training_total), (360, 360));
    assert_eq!((acc.falsely_afforded, acc.falsely_forbidden), (0, 0));
    assert_eq!(model.affordances(), Affordances::from_masks(ORACLE_MASKS));
    assert_eq!(model.network().next_states(), NEXT);
}

#[test]
fn train_affordances_with_the_scaled_encoding_writes_a_model_runs_use() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("little.data");
    let model = dir.path().join("scaled.model");
    let o = irlab(&[
        "collect-affordances",
        "--runs",
        "1",
        "--episodes",
        "100",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let observed = DataSet::load(&data).unwrap();
    let o = irlab(&[
        "train-affordances",
        "--encoding",
        "scaled",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    let n = observed.samples.len();
    for line in [
        "affordance model: scaled encoding: 2 inputs",
        "46 and 8 tanh units",
        &format!("accuracy on the training pairs: {n}/{n} (100.0 %)"),
        "attempt  seed",
        "mean squared error (states²)",
    ] {
        assert!(report.contains(line), "{line}: {report}");
    }
    let loaded = Model::load(&model).unwrap();
    assert_eq!(loaded.encoding(), Encoding::Scaled);
    assert_eq!(loaded.network().wrong_pairs(&observed.samples), 0);

    let out = dir.path().join("run");
    let o = irlab(&[
        "run",
        "--method",
        "aff",
        "--runs",
        "2",
        "--episodes",
        "2",
        "--max-steps",
        "200",
        "--affordances",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: toml::Table = fs::read_to_string(out.join("run.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let detail = manifest["affordances"]["detail"].as_str().unwrap();
    assert!(detail.contains("scaled encoding"), "{detail}");
}

#[test]
fn train_affordances_refuses_bad_encodings_and_settings_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.model");
    let out = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["--encoding", "ternary"],
            "invalid value 'ternary' for '--encoding <ENCODING>': unknown encoding 'ternary'; allowed: binary, scaled",
        ),
        (
            &["--mu-max", "inf"],
            "--mu-max inf: must be finite and at least the initial damping (0.001)",
        ),
        (&["--mu-max", "NaN"], "--mu-max NaN: must be finite"),
        (
            &["--mu-max", "1e-4"],
            "--mu-max 0.0001: must be finite and at least the initial damping (0.001)",
        ),
        (
            &["--encoding", "scaled", "--mu-initial", "inf"],
            "--mu-initial inf: must be a finite number of at least 1e-20",
        ),
        (&["--mu-initial", "0"], "--mu-initial 0: must be"),
        (
            &["--mu-decrease", "1"],
            "--mu-decrease 1: must be between 0 and 1",
        ),
        (
            &["--mu-increase", "1"],
            "--mu-increase 1: must be a finite number above 1",
        ),
        (
            &["--mu-increase", "1.0001"],
            "--mu-increase 1.0001: must be at least 1.9953 with a maximum damping of 1e10",
        ),
        (
            &["--target-mse", "-1"],
            "--target-mse -1: must be a finite number above 0",
        ),
        (
            &["--target-mse", "inf"],
            "--target-mse inf: must be a finite number above 0",
        ),
        (
            &["--max-iterations", "0"],
            "--max-iterations 0: must be between 1 and 100000",
        ),
        (
            &["--max-iterations", "100001"],
            "--max-iterations 100001: must be between 1 and 100000",
        ),
        (
            &["--max-attempts", "0"],
            "--max-attempts 0: must be between 1 and 1000",
        ),
        (
            &["--encoding", "scaled", "--max-attempts", "5000"],
            "--max-attempts 5000: must be between 1 and 1000",
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["train-affordances", "--out", out];
        args.extend_from_slice(extra);
        let o = irlab(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{extra:?}: {err}");
        assert!(err.contains(expected), "{extra:?}: {err}");
        assert!(
            !std::path::Path::new(out).exists(),
            "{extra:?} wrote a model"
        );
    }
}
