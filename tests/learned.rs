//! Learned affordances: the default network learns the task, agents using it never fail, and
//! what a wrong model does shows in the results.

use crate::common::{Everything, assert_refused, experiment_with, irlab, irlab_command, stderr};
use irlab::engine::parallel::run_threads;
use irlab::engine::{Method, Outcome};
use irlab::learned::{self, Collection, DataSet};
use irlab::mlp::TrainConfig;
use irlab::params::ExperimentSpec;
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
