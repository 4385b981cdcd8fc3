//! External advisors and the human-proxy with real processes: `irlab advisor`,
//! `irlab human-proxy` (simulated, and driven through a terminal), attached to `irlab run`.

use crate::common::{finish, irlab, signal, spawn_irlab, stderr, wait_until};
use irlab::ipc::Scope;
use irlab_schemas::rows::EpisodeRow;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Child;

pub(crate) fn trainer(dir: &Path) -> PathBuf {
    let path = dir.join("trainer.bin");
    let o = irlab(&["train-trainer", "--out", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    path
}

/// Advisors serving the experiment in `out` now.
pub(crate) fn advisors_attached(out: &Path) -> usize {
    let scope = Scope::for_dir(out).unwrap();
    let node = scope.node("test-probe").unwrap();
    irlab::advice::advisors_attached(&irlab::advice::advice_service(&node).unwrap())
}

/// Starts an advisor-like process attached to `out` and waits until it serves.
pub(crate) fn attach(args: &[&str], out: &Path) -> Child {
    let child = spawn_irlab(args);
    wait_until(60, "the advisor to attach", || {
        out.is_dir() && advisors_attached(out) > 0
    });
    child
}

fn rows(out: &Path) -> Vec<EpisodeRow> {
    csv::Reader::from_path(out.join("episodes.csv"))
        .unwrap()
        .deserialize()
        .map(|r| r.unwrap())
        .collect()
}

fn advice(out: &Path) -> toml::Table {
    let manifest: toml::Table = fs::read_to_string(out.join("run.toml"))
        .unwrap()
        .parse()
        .unwrap();
    manifest["advice"].as_table().unwrap().clone()
}

fn int(t: &toml::Table, key: &str) -> i64 {
    t[key].as_integer().unwrap()
}

/// Stops an advisor; returns what it printed.
pub(crate) fn stop(child: Child) -> String {
    signal(child.id(), libc::SIGTERM);
    let o = finish(child, 30);
    assert!(o.status.success(), "{:?}: {}", o.status, stderr(&o));
    stderr(&o)
}

/// The number in an advisor's closing "answered N questions".
fn answered_by(printed: &str) -> i64 {
    printed
        .split("answered ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {printed:?}"))
}

#[test]
fn an_external_advisor_with_consistency_one_gives_the_builtin_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let t = trainer(dir.path());
    let ext = dir.path().join("external");
    let advisor = attach(
        &[
            "advisor",
            "--trainer",
            t.to_str().unwrap(),
            "--attach",
            ext.to_str().unwrap(),
        ],
        &ext,
    );
    let common = [
        "run",
        "--method",
        "irl",
        "--runs",
        "30",
        "--episodes",
        "25",
        "--feedback",
        "0.6",
    ];
    let mut args = common.to_vec();
    // A deadline no answer misses even on a loaded machine: the bytes need every answer.
    args.extend([
        "--advisor",
        "external",
        "--advice-timeout-ms",
        "600000",
        "--out",
        ext.to_str().unwrap(),
    ]);
    let o = irlab(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    stop(advisor);

    let builtin = dir.path().join("builtin");
    let mut args = common.to_vec();
    args.extend([
        "--trainer",
        t.to_str().unwrap(),
        "--consistency",
        "1",
        "--out",
        builtin.to_str().unwrap(),
    ]);
    let o = irlab(&args);
    assert!(o.status.success(), "{}", stderr(&o));

    assert_eq!(
        fs::read(ext.join("episodes.csv")).unwrap(),
        fs::read(builtin.join("episodes.csv")).unwrap()
    );
    let a = advice(&ext);
    assert_eq!(a["advisor"].as_str(), Some("external"));
    assert!(int(&a, "asked") > 0);
    assert_eq!(int(&a, "answered"), int(&a, "asked"));
    assert_eq!(int(&a, "timed_out"), 0);
    assert!(a.contains_key("latency_p50_ms") && a.contains_key("latency_p99_ms"));
    assert!(Scope::for_dir(&ext).unwrap().leftover_files().is_empty());
}

#[test]
fn with_two_advisors_every_question_is_answered_once() {
    let dir = tempfile::tempdir().unwrap();
    let t = trainer(dir.path());
    let out = dir.path().join("two");
    let first = attach(
        &[
            "advisor",
            "--trainer",
            t.to_str().unwrap(),
            "--attach",
            out.to_str().unwrap(),
        ],
        &out,
    );
    let second = spawn_irlab(&[
        "advisor",
        "--trainer",
        t.to_str().unwrap(),
        "--attach",
        out.to_str().unwrap(),
        "--seed",
        "9",
    ]);
    wait_until(60, "two advisors", || advisors_attached(&out) == 2);
    // Long enough (some 35 000 questions) that both advisors get to answer even when one is
    // not scheduled for a while on a loaded machine.
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "100",
        "--episodes",
        "20",
        "--advisor",
        "external",
        // No answer may miss its deadline, even on a loaded machine: every one is counted.
        "--advice-timeout-ms",
        "600000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let by_first = answered_by(&stop(first));
    let by_second = answered_by(&stop(second));
    let a = advice(&out);
    // Both advisors answered the questions they saw; each question counts once.
    assert!(by_first > 0 && by_second > 0, "{by_first} and {by_second}");
    assert!(
        by_first + by_second > int(&a, "asked"),
        "{by_first} + {by_second} vs {a:?}"
    );
    assert_eq!(int(&a, "answered"), int(&a, "asked"), "{a:?}");
    let answered: u64 = rows(&out).iter().map(|r| r.advice_answered).sum();
    assert_eq!(answered as i64, int(&a, "asked"));
}

#[test]
fn a_simulated_person_helps_learning_and_is_asked_about_l_times_the_actions() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("proxy");
    let log = dir.path().join("proxy.jsonl");
    let proxy = attach(
        &[
            "human-proxy",
            "--attach",
            out.to_str().unwrap(),
            "--simulate",
            "--consistency",
            "0.8",
            "--latency-ms",
            "2",
            "--log",
            log.to_str().unwrap(),
        ],
        &out,
    );
    let o = irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "100",
        "--episodes",
        "10",
        "--advisor",
        "external",
        // Every question must be answered, even when the proxy waits for a core.
        "--advice-timeout-ms",
        "600000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    stop(proxy);

    let aff = dir.path().join("aff");
    let o = irlab(&[
        "run",
        "--method",
        "aff",
        "--runs",
        "100",
        "--episodes",
        "10",
        "--out",
        aff.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let proxied = rows(&out);
    let (mut asked, mut decisions) = (0.0, 0.0);
    for r in &proxied {
        asked += r.advice_asked as f64;
        // Every action but the first of an episode is a chance to ask (the last only when it
        // does not end the episode, which all of these do).
        decisions += r.mean_steps * r.runs as f64 - r.runs as f64;
    }
    let expected = 0.5 * decisions;
    let sd = (decisions * 0.25).sqrt();
    assert!(
        (asked - expected).abs() < 5.0 * sd,
        "asked {asked}, expected {expected} ± {sd}"
    );
    let answered: u64 = proxied.iter().map(|r| r.advice_answered).sum();
    assert_eq!(answered as f64, asked);
    assert_eq!(
        fs::read_to_string(&log).unwrap().lines().count() as f64,
        asked
    );

    // Learning is faster than without a trainer over the first 10 episodes, by 3 standard errors.
    let mean_and_se = |rows: &[EpisodeRow]| {
        let n = rows.len() as f64;
        let mean = rows.iter().map(|r| r.mean_steps).sum::<f64>() / n;
        let se = (rows
            .iter()
            .map(|r| r.ci95_steps.unwrap().powi(2))
            .sum::<f64>())
        .sqrt()
            / n
            / 1.98;
        (mean, se)
    };
    let (p, p_se) = mean_and_se(&proxied);
    let (a, a_se) = mean_and_se(&rows(&aff));
    assert!(
        p + 3.0 * (p_se.powi(2) + a_se.powi(2)).sqrt() < a,
        "proxy {p} ± {p_se}, aff {a} ± {a_se}"
    );
}

#[test]
fn an_advisor_killed_mid_run_leaves_timeouts_and_a_new_one_takes_over() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    let first_log = dir.path().join("first.jsonl");
    let second_log = dir.path().join("second.jsonl");
    let proxy_args = |log: &Path| {
        vec![
            "human-proxy".to_string(),
            "--attach".into(),
            out.to_str().unwrap().into(),
            "--simulate".into(),
            "--latency-ms".into(),
            "1".into(),
            "--log".into(),
            log.to_str().unwrap().into(),
        ]
    };
    let args: Vec<String> = proxy_args(&first_log);
    let first = attach(&args.iter().map(String::as_str).collect::<Vec<_>>(), &out);
    // With --wait-for-advisor, questions asked while no advisor is attached wait for their
    // deadline, so the run is still asking when the new advisor comes.
    let run = spawn_irlab(&[
        "run",
        "--method",
        "irl",
        "--runs",
        "30",
        "--episodes",
        "30",
        "--advisor",
        "external",
        "--advice-timeout-ms",
        "100",
        "--wait-for-advisor",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_until(60, "some answers", || {
        fs::read_to_string(&first_log).is_ok_and(|l| l.lines().count() > 200)
    });
    signal(first.id(), libc::SIGKILL);
    let _ = finish(first, 10);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let args: Vec<String> = proxy_args(&second_log);
    let second = attach(&args.iter().map(String::as_str).collect::<Vec<_>>(), &out);
    let o = finish(run, 300);
    assert!(o.status.success(), "{}", stderr(&o));
    stop(second);
    let a = advice(&out);
    assert!(int(&a, "timed_out") > 0, "{a:?}");
    let second_answers = fs::read_to_string(&second_log)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"outcome\":\"answered\""))
        .count() as i64;
    assert!(second_answers > 0, "the new advisor was not used");
    // More answers counted than the first advisor ever sent: the new one's were used too.
    let first_answers = fs::read_to_string(&first_log)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"outcome\":\"answered\""))
        .count() as i64;
    assert!(
        int(&a, "answered") > first_answers,
        "{a:?}, first sent {first_answers}"
    );
    assert_eq!(int(&a, "asked"), int(&a, "answered") + int(&a, "timed_out"));
}

/// A person at a terminal: tmux runs the human-proxy, the test types like a person.
#[test]
fn a_person_answers_three_questions_at_the_terminal() {
    if std::process::Command::new("tmux")
        .arg("-V")
        .output()
        .is_err()
    {
        panic!("this test drives the human-proxy through tmux: install tmux (see README)");
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("person");
    let log = dir.path().join("person.jsonl");
    let session = format!("irlab-test-{}", std::process::id());
    let tmux = |args: &[&str]| {
        let o = std::process::Command::new("tmux")
            .args(args)
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let command = format!(
        "IRLAB_CACHE_DIR={} {} human-proxy --attach {} --log {}",
        Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("irlab-cache")
            .display(),
        env!("CARGO_BIN_EXE_irlab"),
        out.display(),
        log.display()
    );
    tmux(&[
        "new-session",
        "-d",
        "-s",
        &session,
        "-x",
        "200",
        "-y",
        "50",
        &command,
    ]);
    let screen = || tmux(&["capture-pane", "-p", "-t", &session]);
    wait_until(60, "the human-proxy to start", || {
        screen().contains("Waiting for questions")
    });
    let run = spawn_irlab(&[
        "run",
        "--method",
        "irl",
        "--feedback",
        "1",
        "--runs",
        "1",
        "--episodes",
        "1",
        "--threads",
        "1",
        "--batch",
        "1",
        "--advisor",
        "external",
        "--advice-timeout-ms",
        "60000",
        "--out",
        out.to_str().unwrap(),
    ]);
    for (i, keys) in ["1", "", "2"].iter().enumerate() {
        wait_until(60, "a question on the screen", || {
            screen().matches("Advise [1-").count() > i
        });
        let s = screen();
        assert!(
            s.contains("Situation:") && s.contains("The apprentice is about to:"),
            "{s}"
        );
        if !keys.is_empty() {
            tmux(&["send-keys", "-t", &session, keys]);
        }
        tmux(&["send-keys", "-t", &session, "Enter"]);
    }
    wait_until(60, "the fourth question", || {
        screen().matches("Advise [1-").count() > 3
    });
    tmux(&["send-keys", "-t", &session, "q", "Enter"]);
    let o = finish(run, 300);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = tmux(&["kill-session", "-t", &session]);

    let lines: Vec<serde_json::Value> = fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let given: Vec<&str> = lines
        .iter()
        .map(|l| l["outcome"].as_str().unwrap())
        .collect();
    assert_eq!(given, ["answered", "let it be", "answered"], "{lines:?}");
    assert!(lines[1]["answer"].is_null());
    let rows = rows(&out);
    let answered: u64 = rows.iter().map(|r| r.advice_answered).sum();
    let advised = rows[0].advice_rate * rows[0].mean_steps;
    assert_eq!(answered, 3);
    assert!((advised - 2.0).abs() < 1e-9, "{advised}");
    let a = advice(&out);
    assert_eq!(int(&a, "asked"), int(&a, "answered") + int(&a, "timed_out"));
}

/// A million questions and more through two advisors, one killed halfway: the other answers
/// every question (each once: the copy of the dead one never arrives, the second answer of a
/// question is counted late), so nothing times out and the results are the built-in teacher's.
#[test]
fn under_load_no_answer_is_lost_when_one_of_two_advisors_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let t = trainer(dir.path());
    let out = dir.path().join("load");
    let advisor = |seed: &str| {
        spawn_irlab(&[
            "advisor",
            "--trainer",
            t.to_str().unwrap(),
            "--attach",
            out.to_str().unwrap(),
            "--seed",
            seed,
        ])
    };
    let doomed = advisor("1");
    let survivor = advisor("2");
    wait_until(60, "two advisors", || {
        out.is_dir() && advisors_attached(&out) == 2
    });
    let common = [
        "run",
        "--method",
        "irl",
        "--feedback",
        "1",
        "--runs",
        "5000",
        "--episodes",
        "100",
        "--threads",
        "2",
    ];
    let mut args = common.to_vec();
    // No answer may miss its deadline, even on a loaded machine: the bytes need every one.
    args.extend([
        "--advisor",
        "external",
        "--advice-timeout-ms",
        "600000",
        "--out",
        out.to_str().unwrap(),
    ]);
    let mut run = spawn_irlab(&args);
    // Halfway, by the questions the advisors have seen (the surviving one's answers are
    // counted by the apprentices only at the end, so go by time and check the run was going).
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let running = run.try_wait().unwrap().is_none();
    signal(doomed.id(), libc::SIGKILL);
    let _ = finish(doomed, 10);
    let o = finish(run, 600);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(running, "the run ended before the advisor was killed");
    let by_survivor = answered_by(&stop(survivor));

    let a = advice(&out);
    let asked = int(&a, "asked");
    assert!(asked >= 1_000_000, "only {asked} questions");
    // Every question closed exactly once: answered in time, none timed out or refused.
    assert_eq!(int(&a, "answered") + int(&a, "timed_out"), asked, "{a:?}");
    assert_eq!(int(&a, "timed_out"), 0, "{a:?}");
    assert_eq!(int(&a, "rejected"), 0, "{a:?}");
    // Both answered; a question's second answer counts once, as late (or is not sent at all
    // when the apprentice has already let go of the request).
    assert!(
        by_survivor > 0 && by_survivor <= asked,
        "{by_survivor} of {a:?}"
    );
    assert!(int(&a, "late_or_duplicate") <= asked, "{a:?}");
    let per_episode: u64 = rows(&out).iter().map(|r| r.advice_answered).sum();
    assert_eq!(per_episode as i64, asked);

    let builtin = dir.path().join("builtin");
    let mut args = common.to_vec();
    args.extend([
        "--trainer",
        t.to_str().unwrap(),
        "--consistency",
        "1",
        "--out",
        builtin.to_str().unwrap(),
    ]);
    let o = irlab(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        fs::read(out.join("episodes.csv")).unwrap()
            == fs::read(builtin.join("episodes.csv")).unwrap(),
        "the results differ from the built-in teacher's"
    );
}
