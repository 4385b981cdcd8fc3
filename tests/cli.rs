//! The `irlab` binary: outputs, and clear errors with exit code 2 for bad input.

use crate::common::{assert_refused, assert_refused_with, irlab, irlab_command, stderr};
use std::fs;

fn out_dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn run_writes_episodes_runs_and_manifest() {
    let dir = out_dir();
    let out = dir.path().join("r");
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "7",
        "--episodes",
        "12",
        "--per-run",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let episodes = fs::read_to_string(out.join("episodes.csv")).unwrap();
    let mut lines = episodes.lines();
    assert_eq!(
        lines.next().unwrap(),
        "episode,runs,success_rate,failure_rate,truncated_rate,mean_steps,std_steps,ci95_steps,mean_steps_success,mean_reward,std_reward,ci95_reward,advice_rate,advice_asked,advice_answered,advice_timed_out,advice_rejected,advice_given,advice_followed,asks,attention,budget_left,feedback_given,feedback_right,feedback_wrong"
    );
    assert_eq!(lines.count(), 12);
    let runs = fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(runs.lines().count(), 1 + 7 * 12);
    assert!(runs.starts_with(
        "run,episode,steps,outcome,reward,advised,advice_given,asks,attention,budget_left,feedback_given,feedback_right,feedback_wrong\n0,1,"
    ));
    let manifest: toml::Table = fs::read_to_string(out.join("run.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(manifest["experiment"]["feedback"].as_float(), Some(0.5));
    assert_eq!(manifest["trainer"]["source"].as_str(), Some("default"));
    // No temporary files are left behind.
    let mut names: Vec<_> = fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["episodes.csv", "run.toml", "runs.csv", "summary.csv"]
    );
}

#[test]
fn a_reading_is_recorded_with_the_rules_it_resolved_to() {
    let dir = out_dir();
    let out = dir.path().join("r");
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "3",
        "--episodes",
        "5",
        "--reading",
        "authors",
        "--update",
        "q-learning",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: toml::Table = fs::read_to_string(out.join("run.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let e = &manifest["experiment"];
    assert_eq!(e["reading"].as_str(), Some("authors"));
    assert_eq!(e["q_init_max"].as_float(), Some(0.01));
    assert_eq!(e["failure_q"].as_float(), Some(-0.1));
    // The explicit value overrides the reading's.
    assert_eq!(e["update"].as_str(), Some("q-learning"));
    // The default trainer was trained under the experiment's reading.
    let detail = manifest["trainer"]["detail"].as_str().unwrap();
    assert!(detail.contains("authors reading"), "{detail}");
    // The rerun command gives the same results.
    let rerun = manifest["rerun"].as_str().unwrap();
    assert!(
        rerun.contains("--reading authors --q-init-max 0.01 --failure-q -0.1 --update q-learning"),
        "{rerun}"
    );
    let again = dir.path().join("again");
    let args: Vec<String> = rerun
        .split_whitespace()
        .skip(1)
        .map(|a| {
            if a == out.to_str().unwrap() {
                again.to_str().unwrap().to_string()
            } else {
                a.to_string()
            }
        })
        .collect();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = irlab(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        fs::read(out.join("episodes.csv")).unwrap(),
        fs::read(again.join("episodes.csv")).unwrap()
    );
}

#[test]
fn per_run_rows_aggregate_to_the_episode_rows() {
    let dir = out_dir();
    let out = dir.path().join("r");
    let o = irlab(&[
        "run",
        "--method",
        "rl",
        "--runs",
        "9",
        "--episodes",
        "30",
        "--per-run",
        "--threads",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut runs = csv::Reader::from_path(out.join("runs.csv")).unwrap();
    let mut steps = [0u64; 30];
    let mut failures = [0u64; 30];
    for row in runs.deserialize::<irlab_schemas::rows::RunRow>() {
        let row = row.unwrap();
        steps[row.episode as usize - 1] += row.steps as u64;
        failures[row.episode as usize - 1] += (row.outcome == "failure") as u64;
    }
    let mut eps = csv::Reader::from_path(out.join("episodes.csv")).unwrap();
    for row in eps.deserialize::<irlab_schemas::rows::EpisodeRow>() {
        let row = row.unwrap();
        let e = row.episode as usize - 1;
        assert_eq!(row.mean_steps, steps[e] as f64 / 9.0);
        assert_eq!(row.failure_rate, failures[e] as f64 / 9.0);
    }
}

#[test]
fn the_same_command_gives_the_same_bytes_whatever_the_threads() {
    let dir = out_dir();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    for (out, threads) in [(&a, "1"), (&b, "3")] {
        let o = irlab(&[
            "run",
            "--method",
            "aff",
            "--runs",
            "20",
            "--episodes",
            "50",
            "--threads",
            threads,
            "--batch",
            "6",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(
        fs::read(a.join("episodes.csv")).unwrap(),
        fs::read(b.join("episodes.csv")).unwrap()
    );
}

fn assert_bad_input(args: &[&str], expected: &[&str]) {
    assert_refused(args, expected);
}

#[test]
fn bad_values_exit_with_code_2_and_one_line() {
    let dir = out_dir();
    let out = dir.path().join("r");
    let out = out.to_str().unwrap();
    let base = |extra: &[&'static str]| {
        let mut v: Vec<&str> = vec!["run", "--out", out];
        v.extend_from_slice(extra);
        for flag in ["--runs", "--episodes"] {
            if !extra.contains(&flag) {
                v.extend([flag, "2"]);
            }
        }
        v
    };
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--method", "irl", "--feedback", "1.5"],
            &["--feedback 1.5", "[0, 1]"],
        ),
        (
            &["--method", "irl", "--consistency", "-0.1"],
            &["--consistency -0.1", "[0, 1]"],
        ),
        (
            &["--method", "irl", "--decay", "0"],
            &["--decay 0", "(0, 1]"],
        ),
        (&["--method", "irl", "--decay", "1.2"], &["--decay 1.2"]),
        (
            &["--method", "aff", "--alpha", "0"],
            &["--alpha 0", "(0, 1]"],
        ),
        (&["--method", "aff", "--alpha", "1.5"], &["--alpha 1.5"]),
        (&["--method", "aff", "--gamma", "-1"], &["--gamma -1"]),
        (&["--method", "aff", "--epsilon", "2"], &["--epsilon 2"]),
        (&["--method", "aff", "--epsilon", "nan"], &["--epsilon NaN"]),
        (&["--method", "aff", "--max-steps", "0"], &["--max-steps 0"]),
        (&["--method", "aff", "--runs", "0"], &["--runs 0"]),
        (&["--method", "aff", "--episodes", "0"], &["--episodes 0"]),
        (&["--method", "aff", "--threads", "0"], &["--threads 0"]),
        (
            &["--method", "aff", "--feedback", "0.5"],
            &["--feedback 0.5", "irl"],
        ),
        (&["--method", "sarsa"], &["sarsa", "rl, aff, irl"]),
        (&["--method", "aff", "--runs", "many"], &["many"]),
        (
            &["--method", "rl", "--trainer", "x.bin"],
            &["--trainer", "irl"],
        ),
        (
            &["--method", "aff", "--reading", "paper"],
            &["--reading paper", "text, authors"],
        ),
        (
            &["--method", "aff", "--q-init-max", "0"],
            &["--q-init-max 0", "(0, 1e30]"],
        ),
        (
            &["--method", "aff", "--q-init-max", "inf"],
            &["--q-init-max inf"],
        ),
        (
            &["--method", "rl", "--failure-q", "x"],
            &["--failure-q x", "number"],
        ),
        (
            &["--method", "rl", "--update", "td"],
            &["--update td", "sarsa, q-learning"],
        ),
        (
            &["--method", "aff", "--max-steps", "-3"],
            &["--max-steps -3"],
        ),
        (
            &["--method", "irl", "--advice", "mistke"],
            &["--advice mistke", "did you mean mistake?", "ask-uncertain"],
        ),
        (
            &["--method", "aff", "--advice", "early"],
            &["--advice early", "only to method irl"],
        ),
        (
            &["--method", "irl", "--advice", "early", "--feedback", "0.5"],
            &["--feedback 0.5", "random and advise", "--advice early"],
        ),
        (
            &[
                "--method",
                "irl",
                "--advice",
                "importance",
                "--ask-threshold",
                "0.1",
            ],
            &["--ask-threshold 0.1", "ask-uncertain"],
        ),
        (
            &[
                "--method",
                "irl",
                "--advice",
                "random",
                "--threshold",
                "0.1",
            ],
            &["--threshold 0.1", "importance"],
        ),
        (
            &["--method", "irl", "--advice", "early", "--budget", "-1"],
            &["--budget -1"],
        ),
        (
            &["--method", "irl", "--advice", "early", "--follow", "1.5"],
            &["--follow 1.5", "[0, 1]"],
        ),
        (
            &[
                "--method",
                "irl",
                "--advice",
                "early",
                "--bad-advice",
                "best",
            ],
            &["--bad-advice best", "worst, random"],
        ),
        (
            &["--method", "irl", "--advice", "joint", "--threshold", "nan"],
            &["--threshold NaN"],
        ),
        (
            &[
                "--method",
                "irl",
                "--advice",
                "advise",
                "--assumed-consistency",
                "0.4",
            ],
            &["--assumed-consistency 0.4", "(0.5, 1]"],
        ),
        (
            &[
                "--method",
                "irl",
                "--advice",
                "advise",
                "--consistency",
                "0.3",
            ],
            &["--assumed-consistency 0.3", "defaults to consistency"],
        ),
        (
            &["--method", "irl", "--advice", "advise", "--budget", "5"],
            &["--budget 5", "advise"],
        ),
        (
            &["--method", "aff", "--exploration", "softmax", "--tau", "0"],
            &["--tau 0", "[1e-30, 1e30]"],
        ),
        (
            &[
                "--method",
                "aff",
                "--exploration",
                "softmax",
                "--epsilon",
                "0.1",
            ],
            &["--epsilon 0.1", "egreedy"],
        ),
        (
            &["--method", "rl", "--exploration", "vdbe", "--tau", "0.5"],
            &["--tau 0.5", "softmax"],
        ),
        (
            &["--method", "rl", "--exploration", "greedy"],
            &["--exploration greedy", "did you mean egreedy?"],
        ),
        (&["--method", "aff", "--sigma", "2"], &["--sigma 2", "vdbe"]),
        (
            &[
                "--method",
                "aff",
                "--exploration",
                "vdbe",
                "--vdbe-epsilon0",
                "2",
            ],
            &["--vdbe-epsilon0 2", "[0, 1]"],
        ),
        (
            &["--method", "aff", "--eval-episodes", "3"],
            &["--eval-episodes 3", "eval_every"],
        ),
        (
            &["--method", "aff", "--eval-every", "5", "--episodes", "2"],
            &["--eval-every 5", "larger than episodes"],
        ),
        (
            &["--method", "aff", "--threshold-steps", "0"],
            &["--threshold-steps 0", "positive"],
        ),
    ];
    for (extra, expected) in cases {
        assert_bad_input(&base(extra), expected);
    }
    assert!(
        !dir.path().join("r").exists(),
        "nothing written for bad input"
    );
}

#[test]
fn an_output_directory_with_results_is_refused_unless_forced() {
    let dir = out_dir();
    let out = dir.path().join("r");
    let args = [
        "run",
        "--method",
        "aff",
        "--runs",
        "2",
        "--episodes",
        "3",
        "--out",
        out.to_str().unwrap(),
    ];
    let mut per_run = args.to_vec();
    per_run.push("--per-run");
    assert!(irlab(&per_run).status.success());
    assert!(out.join("runs.csv").exists());
    let before = fs::read(out.join("episodes.csv")).unwrap();
    assert_bad_input(&args, &["already holds results", "--force"]);
    assert_eq!(fs::read(out.join("episodes.csv")).unwrap(), before);
    // Forced without --per-run: the earlier run's runs.csv must not stay beside the new
    // results, nor a temporary file a killed command left.
    fs::write(out.join("episodes.csv.tmp4242"), "partial").unwrap();
    let mut forced = args.to_vec();
    forced.extend(["--seed", "2", "--force"]);
    assert!(irlab(&forced).status.success());
    let mut names: Vec<_> = fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["episodes.csv", "run.toml", "summary.csv"]);
    assert_ne!(fs::read(out.join("episodes.csv")).unwrap(), before);
    let manifest = fs::read_to_string(out.join("run.toml")).unwrap();
    assert!(manifest.contains("--seed 2"), "{manifest}");
}

#[test]
fn bad_trainer_files_are_refused_clearly() {
    let dir = out_dir();
    let good = dir.path().join("trainer.bin");
    let o = irlab(&["train-trainer", "--out", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = fs::read(&good).unwrap();

    let truncated = dir.path().join("truncated.bin");
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let corrupted = dir.path().join("corrupted.bin");
    let mut c = bytes.clone();
    c[40] ^= 1;
    fs::write(&corrupted, &c).unwrap();
    let version = dir.path().join("version.bin");
    let mut v = bytes.clone();
    v[8] = 99;
    fs::write(&version, &v).unwrap();
    let other = dir.path().join("other.bin");
    fs::write(&other, b"episode,runs\n1,2\n").unwrap();
    let missing = dir.path().join("missing.bin");

    for (file, expected) in [
        (&truncated, "truncated"),
        (&corrupted, "corrupted"),
        (&version, "version 99"),
        (&other, "not an irlab trainer file"),
        (&missing, "cannot read"),
    ] {
        let out = dir.path().join("out");
        assert_bad_input(
            &[
                "run",
                "--method",
                "irl",
                "--runs",
                "2",
                "--episodes",
                "2",
                "--trainer",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            &[file.to_str().unwrap(), expected],
        );
    }
    // The good file works, and the run records it.
    let out = dir.path().join("ok");
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "2",
        "--episodes",
        "2",
        "--trainer",
        good.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest = fs::read_to_string(out.join("run.toml")).unwrap();
    assert!(manifest.contains(good.to_str().unwrap()));
}

#[test]
fn a_trainer_that_does_not_solve_the_task_is_refused() {
    let dir = out_dir();
    let path = dir.path().join("t.bin");
    let o = assert_refused(
        &[
            "train-trainer",
            "--episodes",
            "2",
            "--out",
            path.to_str().unwrap(),
        ],
        &["greedy policy"],
    );
    assert!(stderr(&o).contains("15 actions") || stderr(&o).contains("fails after"));
    assert!(!path.exists());
}

#[test]
fn env_lists_every_pair_as_csv() {
    let o = irlab(&["env", "--format", "csv"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 360);
    assert_eq!(
        rows.iter()
            .filter(|r| r.split(',').nth(2) == Some("-1"))
            .count(),
        247
    );
    assert!(rows.contains(&"0,0,1,get sponge,"));
    assert!(rows.contains(&"4,4,-1,go home,the cup carried home is lost"));
    // A reason with a comma is quoted, so every row has five fields.
    assert!(rows.contains(&"2,0,-1,get sponge,\"the sponge is stored at home, not here\""));
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    assert!(reader.records().all(|r| r.unwrap().len() == 5));
    let o = irlab(&["env"]);
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("both sides dirty; cup on the left side; hand at home holding nothing"));
}

/// `irlab env --format csv` with one environment variable set.
fn env_with(key: &str, value: &str) -> std::process::Output {
    irlab_command()
        .env(key, value)
        .args(["env", "--format", "csv"])
        .output()
        .unwrap()
}

/// An environment variable whose value is refused: exit code 2 naming it and `allowed`.
fn assert_bad_env(key: &str, value: &str, allowed: &str) {
    assert_refused_with(
        &[(key, value)],
        &["env", "--format", "csv"],
        &[&format!("{key}={value}"), allowed],
    );
}

#[test]
fn an_unknown_kernel_is_refused() {
    assert_bad_env("IRLAB_KERNEL", "avx513", "portable");
    assert_bad_env("IRLAB_KERNEL", "avx513", "avx512-v1");
    let o = env_with("IRLAB_KERNEL", "portable");
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_log_filter_that_does_not_parse_is_refused() {
    assert_bad_env("RUST_LOG", "irlab=loud", "irlab=debug");
}

/// `irlab bench --json` lines, parsed.
fn bench_json(args: &[&str]) -> Vec<serde_json::Value> {
    let mut all = vec!["bench", "--json", "--repeat", "1"];
    all.extend(args);
    let o = irlab(&all);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

#[test]
fn bench_measures_every_kernel_on_the_same_work() {
    let lines = bench_json(&["--workload", "irl"]);
    let engines: Vec<_> = lines.iter().filter(|m| m["workload"] == "irl").collect();
    assert!(
        engines.iter().any(|m| m["impl"] == "reference"),
        "{lines:?}"
    );
    assert!(engines.iter().any(|m| m["impl"] == "portable"), "{lines:?}");
    // The work measured is the experiment it names: `irlab run` of the same parameters takes
    // exactly as many env-steps (the sum over episodes of mean steps × runs).
    let dir = out_dir();
    let out = dir.path().join("irl");
    let (runs, episodes) = (engines[0]["runs"].as_u64(), engines[0]["episodes"].as_u64());
    let (runs, episodes) = (runs.unwrap().to_string(), episodes.unwrap().to_string());
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--feedback",
        "0.5",
        "--consistency",
        "1",
        "--affordances",
        "oracle",
        "--runs",
        &runs,
        "--episodes",
        &episodes,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let steps: f64 = csv::Reader::from_path(out.join("episodes.csv"))
        .unwrap()
        .deserialize::<irlab_schemas::rows::EpisodeRow>()
        .map(|r| {
            let r = r.unwrap();
            r.mean_steps * r.runs as f64
        })
        .sum();
    for m in &engines {
        // Every implementation gives the reference's bits, so the same number of env-steps.
        assert_eq!(m["steps"].as_f64().unwrap(), steps.round(), "{m}");
        assert!(m["seconds"].as_f64().unwrap() > 0.0, "{m}");
        assert_eq!(m["repetitions"], 1);
        assert_eq!(m["threads"], 1);
        // The clock after the work, and the cycles per env-step it gives.
        if cfg!(target_arch = "x86_64") {
            let ghz = m["ghz"].as_f64().unwrap();
            assert!((0.1..20.0).contains(&ghz), "{m}");
            let cycles = m["cycles_per_step"].as_f64().unwrap();
            let rate = m["msteps_per_s"].as_f64().unwrap();
            assert!((cycles * rate / (ghz * 1e3) - 1.0).abs() < 1e-9, "{m}");
        }
    }
    // The previous AVX-512 kernel is measured beside the new one for one release, and each
    // way of reading rows beside the other.
    if engines.iter().any(|m| m["impl"] == "avx512") {
        for twin in ["avx512-v1", "avx512-gather"] {
            assert!(engines.iter().any(|m| m["impl"] == twin), "{lines:?}");
        }
    }
    if engines.iter().any(|m| m["impl"] == "avx2") {
        assert!(
            engines.iter().any(|m| m["impl"] == "avx2-gather"),
            "{lines:?}"
        );
    }
    let memory = lines.iter().find(|m| m["workload"] == "memory").unwrap();
    // Rows of 4 slots for the task's affordances, of 8 for rl.
    assert_eq!(memory["q_table_bytes"], 48 * 4 * 4);
    assert_eq!(memory["q_table_bytes_rl"], 48 * 8 * 4);
}

#[test]
fn bench_runs_the_sweep_path_with_one_and_two_workers() {
    let lines = bench_json(&[
        "--workload",
        "sweep",
        "--sweep-points",
        "2",
        "--sweep-runs",
        "100",
    ]);
    let sweep: Vec<_> = lines.iter().filter(|m| m["workload"] == "sweep").collect();
    // The engine alone on 1 and 2 threads, then the default split and whole points, each with
    // 1 and 2 workers.
    assert_eq!(sweep.len(), 6, "{lines:?}");
    assert_eq!(
        (&sweep[0]["threads"], &sweep[1]["threads"]),
        (&1.into(), &2.into())
    );
    let cells: Vec<_> = sweep[2..]
        .iter()
        .map(|m| (m["impl"].as_str().unwrap(), m["workers"].as_u64().unwrap()))
        .collect();
    assert_eq!(
        cells,
        [
            ("sweep", 1),
            ("sweep", 2),
            ("sweep, whole points", 1),
            ("sweep, whole points", 2)
        ]
    );
    for m in &sweep {
        assert_eq!(m["steps"], sweep[0]["steps"], "{m}");
        assert_eq!(m["runs"], 100, "{m}");
    }
    // Whole points: one job per point; the default cuts the points finer for two workers.
    assert_eq!(sweep[4]["jobs"], 2);
    assert_eq!(sweep[5]["jobs"], 2);
    assert!(sweep[3]["jobs"].as_u64().unwrap() > 2, "{:?}", sweep[3]);
    assert!(sweep[3]["cpu_percent"].as_f64().unwrap() > 0.0);
    assert_bad_input(&["bench", "--repeat", "0"], &["--repeat"]);
    assert_bad_input(&["bench", "--sweep-runs", "0"], &["--sweep-runs"]);
}

#[test]
fn a_stall_timeout_that_is_not_positive_is_refused() {
    let dir = out_dir();
    let out = dir.path().join("s");
    for bad in ["0", "nan"] {
        assert_bad_input(
            &[
                "sweep",
                "scripts/sweeps/feedback.toml",
                "--out",
                out.to_str().unwrap(),
                "--stall-timeout-s",
                bad,
            ],
            &["--stall-timeout-s", "positive"],
        );
    }
    assert!(!out.exists());
}
