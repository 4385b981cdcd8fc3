//! `irlab study budgets|exploration` end to end: the files each writes, figures that parse,
//! findings in the report, and a sweep file that `irlab sweep` reruns to the same bytes.

use crate::common::{irlab, stderr};
use std::fs;

fn study_writes_its_files_and_a_sweep_that_reruns(study: &str, figures: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join(study);
    let out_s = out.to_str().unwrap();
    let o = irlab(&[
        "study",
        study,
        "--runs",
        "6",
        "--workers",
        "1",
        "--out",
        out_s,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for figure in figures {
        let svg = fs::read_to_string(out.join(format!("{figure}.svg"))).unwrap();
        roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{figure}.svg: {e}"));
    }
    let report = fs::read_to_string(out.join("report.md")).unwrap();
    let html = fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg"),
        "the HTML report has its figures inline"
    );
    // Every finding printed is in the report.
    let prefix = format!("study {study}: ");
    let findings: Vec<String> = stderr(&o)
        .lines()
        .filter_map(|l| l.strip_prefix(&prefix).map(str::to_string))
        .filter(|l| !l.contains("env-steps in"))
        .collect();
    assert!(!findings.is_empty(), "{}", stderr(&o));
    for f in &findings {
        assert!(report.contains(f.as_str()), "not in report.md: {f}");
    }
    // The sweep file written beside the results reruns to the same episodes.
    let rerun = dir.path().join("rerun");
    let sweep_file = out.join(format!("{study}.toml"));
    let o = irlab(&[
        "sweep",
        sweep_file.to_str().unwrap(),
        "--workers",
        "1",
        "--out",
        rerun.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for file in ["episodes.csv", "summary.csv"] {
        assert_eq!(
            fs::read(out.join("data").join(file)).unwrap(),
            fs::read(rerun.join(file)).unwrap(),
            "{file}"
        );
    }
}

#[test]
fn budgets_writes_figures_findings_and_a_sweep_that_reruns_to_the_same_bytes() {
    study_writes_its_files_and_a_sweep_that_reruns("budgets", &irlab::study::budgets::FIGURES);
}

#[test]
fn exploration_writes_figures_findings_and_a_sweep_that_reruns_to_the_same_bytes() {
    study_writes_its_files_and_a_sweep_that_reruns(
        "exploration",
        &irlab::study::exploration::FIGURES,
    );
}
