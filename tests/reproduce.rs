//! `irlab reproduce` end to end: the files it writes, figures that parse and show their
//! curves, a report whose every number is recomputed here from the sweeps' CSVs with this
//! file's own definitions, and the paper's orderings at full size.

use crate::common::{assert_refused, finish, irlab, spawn_irlab, stderr};
use irlab_schemas::rows::EpisodeRow;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

const FIGURES: [&str; 8] = [
    "fig10", "fig11", "fig12", "fig13", "fig14", "fig15", "fig16", "fig17",
];
const EXPERIMENTS: [&str; 4] = ["baseline", "feedback", "consistency", "decay"];
/// In the order the report shows them.
const READINGS: [&str; 2] = ["authors", "text"];

fn reproduce(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "reproduce",
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
    ];
    args.extend_from_slice(extra);
    finish(spawn_irlab(&args), 600)
}

/// Rows of every point of a sweep's `episodes.csv`, by point id.
fn episodes(dir: &Path) -> BTreeMap<u32, Vec<EpisodeRow>> {
    let mut reader = csv::Reader::from_path(dir.join("episodes.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let row_headers: csv::StringRecord = headers.iter().skip(1).collect();
    let mut by_point: BTreeMap<u32, Vec<EpisodeRow>> = BTreeMap::new();
    for record in reader.records() {
        let record = record.unwrap();
        let rest: csv::StringRecord = record.iter().skip(1).collect();
        by_point
            .entry(record[0].parse().unwrap())
            .or_default()
            .push(rest.deserialize(Some(&row_headers)).unwrap());
    }
    by_point
}

fn moving_average(values: &[f64], width: usize) -> Vec<f64> {
    (0..values.len())
        .map(|i| {
            let from = (i + 1).saturating_sub(width);
            values[from..=i].iter().sum::<f64>() / (i + 1 - from) as f64
        })
        .collect()
}

fn first(hits: impl Iterator<Item = bool>) -> Option<f64> {
    hits.enumerate()
        .find(|(_, h)| *h)
        .map(|(i, _)| (i + 1) as f64)
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// Episodes a..=b named by a key's window suffix: `1_10` (clipped to the curve), `21_30`
/// (absent on a shorter curve), `last_10`, `second_half`.
fn window(suffix: &str, e: usize) -> Option<(usize, usize)> {
    if let Some(n) = suffix.strip_prefix("last_") {
        let n: usize = n.parse().unwrap();
        return Some((e.saturating_sub(n) + 1, e));
    }
    if suffix == "second_half" {
        return Some((e / 2 + 1, e));
    }
    let (a, b) = suffix.split_once('_').unwrap();
    let (a, b): (usize, usize) = (a.parse().unwrap(), b.parse().unwrap());
    if a == 1 {
        Some((1, b.min(e)))
    } else {
        (b <= e).then_some((a, b))
    }
}

/// The report's definitions, written again from their descriptions.
fn recompute(key: &str, rows: &[EpisodeRow]) -> Option<f64> {
    let e = rows.len();
    let steps: Vec<f64> = rows.iter().map(|r| r.mean_steps).collect();
    let reward: Vec<f64> = rows.iter().map(|r| r.mean_reward).collect();
    let success: Vec<f64> = rows.iter().map(|r| r.success_rate).collect();
    let slice = |suffix: &str| window(suffix, e).map(|(a, b)| &rows[a - 1..b]);
    let count = |r: &EpisodeRow| (r.success_rate * r.runs as f64).round();
    if let Some(suffix) = key.strip_prefix("mean_actions_") {
        return slice(suffix).map(|w| mean(w.iter().map(|r| r.mean_steps)));
    }
    if let Some(suffix) = key.strip_prefix("success_rate_") {
        return slice(suffix).map(|w| mean(w.iter().map(|r| r.success_rate)));
    }
    if let Some(suffix) = key.strip_prefix("mean_reward_") {
        return slice(suffix).map(|w| mean(w.iter().map(|r| r.mean_reward)));
    }
    if let Some(suffix) = key.strip_prefix("success_actions_") {
        let w = slice(suffix)?;
        let n: f64 = w.iter().map(count).sum();
        let total: f64 = w
            .iter()
            .filter_map(|r| Some(r.mean_steps_success? * count(r)))
            .sum();
        return (n > 0.0).then(|| total / n);
    }
    if let Some(suffix) = key.strip_prefix("actions_per_success_") {
        let w = slice(suffix)?;
        let p = mean(w.iter().map(|r| r.success_rate));
        return (p > 0.0).then(|| mean(w.iter().map(|r| r.mean_steps)) / p);
    }
    match key {
        "first_success" => first(success.iter().map(|&p| p > 0.0)),
        "first_ma50_success_above_0.1" => {
            first(moving_average(&success, 50).into_iter().map(|p| p > 0.1))
        }
        "ma50_success_at_end" => moving_average(&success, 50).last().copied(),
        "first_success_actions_below_20" => first(
            rows.iter()
                .map(|r| r.mean_steps_success.is_some_and(|s| s < 20.0)),
        ),
        "first_actions_below_20" => first(steps.iter().map(|&s| s < 20.0)),
        "first_reward_above_0.8" => first(reward.iter().map(|&r| r > 0.8)),
        "lowest_ma50_reward" | "episode_of_lowest_ma50_reward" => {
            let smooth = moving_average(&reward, 50);
            let mut best = 0;
            for i in 1..smooth.len() {
                if smooth[i] < smooth[best] {
                    best = i;
                }
            }
            Some(if key == "lowest_ma50_reward" {
                smooth[best]
            } else {
                (best + 1) as f64
            })
        }
        "ma50_reward_at_end" => moving_average(&reward, 50).last().copied(),
        "peak_ma5_actions" | "episode_of_peak_ma5_actions" => {
            let smooth = moving_average(&steps, 5);
            let mut best = 4;
            for i in 5..smooth.len() {
                if smooth[i] > smooth[best] {
                    best = i;
                }
            }
            Some(if key == "peak_ma5_actions" {
                smooth[best]
            } else {
                (best + 1) as f64
            })
        }
        other => panic!("the report has a number this test does not know: {other}"),
    }
}

fn format(unit: &str, value: Option<f64>, episodes: u32) -> String {
    match (unit, value) {
        ("episode", Some(v)) => format!("{v:.0}"),
        ("episode", None) => format!("not within {episodes}"),
        ("rate", Some(v)) => format!("{:.1} %", 100.0 * v),
        ("actions", Some(v)) => format!("{v:.1}"),
        ("reward", Some(v)) => format!("{v:.3}"),
        (_, None) => "—".into(),
        (other, _) => panic!("unknown unit {other}"),
    }
}

fn same(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(1.0),
        (None, None) => true,
        _ => false,
    }
}

/// Equal JSON, numbers up to the last bits (serde_json's default float parsing may be off by
/// an ulp).
fn assert_close(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            assert!(same(x.as_f64(), y.as_f64()), "{at}: {x} vs {y}")
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                assert_close(x, y, &format!("{at}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                assert_close(v, &y[k], &format!("{at}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// The header and the cells of the Markdown table row of `description` and `curve` in the
/// section titled `title`.
fn markdown_row(
    md: &str,
    title: &str,
    description: &str,
    curve: &str,
) -> (Vec<String>, Vec<String>) {
    let section = md
        .split("\n## ")
        .find(|s| s.starts_with(title))
        .unwrap_or_else(|| panic!("report.md has no section {title}"));
    let cells = |line: &str| -> Vec<String> {
        line.trim()
            .trim_matches('|')
            .split(" | ")
            .map(|c| c.trim().to_string())
            .collect()
    };
    let header = section
        .lines()
        .find(|l| l.starts_with("| measure | curve |"))
        .map(cells)
        .unwrap();
    let row = section
        .lines()
        .find(|l| l.starts_with(&format!("| {description} | {curve} |")))
        .map(cells)
        .unwrap_or_else(|| panic!("{title}: no row {description} / {curve}"));
    (header, row)
}

/// The report's distance of a headline number from the paper's, written again.
fn distance(value: Option<f64>, paper: f64) -> f64 {
    match value {
        None => 1.0,
        Some(v) if v == paper => 0.0,
        Some(v) => ((v - paper).abs() / (v.abs() + paper.abs())).min(1.0),
    }
}

fn legends(figure: &str) -> Vec<String> {
    let levels = |key: &str| {
        [0.1, 0.3, 0.5, 0.7, 0.9]
            .iter()
            .map(|v| format!("{key} = {v}"))
            .chain(["aff (L = 0)".to_string()])
            .collect::<Vec<_>>()
    };
    let mut labels: Vec<String> = match figure {
        "fig10" => [
            "aff: actions",
            "rl: actions of successful runs",
            "aff: success rate",
            "rl: success rate",
        ]
        .map(String::from)
        .to_vec(),
        "fig11" => ["rl: reward per episode", "rl: 50-episode moving average"]
            .map(String::from)
            .to_vec(),
        "fig12" => vec!["aff: reward".into()],
        "fig13" | "fig14" => levels("L"),
        "fig15" | "fig16" => levels("C"),
        "fig17" => levels("L0"),
        other => panic!("{other}"),
    };
    if ["fig12", "fig14", "fig16"].contains(&figure) {
        labels.push("reward 0.8".into());
    }
    labels
}

/// Every figure parses as XML and names each of its curves in the legend, with a line drawn
/// for each.
fn check_figures(out: &Path) {
    for figure in FIGURES {
        let text = fs::read_to_string(out.join(format!("{figure}.svg"))).unwrap();
        let doc = roxmltree::Document::parse(&text)
            .unwrap_or_else(|e| panic!("{figure}.svg is not well-formed XML: {e}"));
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        let texts: Vec<&str> = doc
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text())
            .map(str::trim)
            .collect();
        assert!(
            texts
                .iter()
                .any(|t| t.starts_with(&format!("Fig. {} ", figure.trim_start_matches("fig")))),
            "{figure}: no caption in {texts:?}"
        );
        let expected = legends(figure);
        for label in &expected {
            assert!(
                texts.contains(&label.as_str()),
                "{figure}: no legend entry {label:?} in {texts:?}"
            );
        }
        let lines = doc
            .descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .count();
        // One line per curve plus one per legend sample, at least.
        assert!(
            lines >= 2 * expected.len(),
            "{figure}: {lines} polylines for {} series",
            expected.len()
        );
    }
}

#[test]
fn a_short_reproduction_writes_everything_and_its_report_matches_the_data() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("repro");
    let run = reproduce(
        &out,
        &[
            "--runs",
            "12",
            "--baseline-episodes",
            "60",
            "--irl-episodes",
            "20",
        ],
    );
    assert!(run.status.success(), "{}", stderr(&run));
    let log = stderr(&run);
    assert!(
        log.contains(&format!("report in {}", out.join("report.md").display())),
        "{log}"
    );

    for reading in READINGS {
        for name in EXPERIMENTS {
            let base = out.join(reading);
            assert!(
                base.join(format!("sweeps/{name}.toml")).is_file(),
                "{reading}/{name}"
            );
            for file in ["episodes.csv", "points.csv", "manifest.toml", "sweep.toml"] {
                assert!(
                    base.join("data").join(name).join(file).is_file(),
                    "{reading}/{name}/{file}"
                );
            }
        }
    }
    let report: Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let md = fs::read_to_string(out.join("report.md")).unwrap();
    let readings = report["readings"].as_array().unwrap();
    assert_eq!(
        readings
            .iter()
            .map(|r| r["reading"].as_str().unwrap())
            .collect::<Vec<_>>(),
        READINGS
    );
    // The closer reading's figures in the output directory, the other's in its own.
    let closer = report["comparison"]["closer"].as_str().unwrap();
    check_figures(&out);
    for reading in READINGS.iter().filter(|r| **r != closer) {
        check_figures(&out.join(reading));
        assert!(!out.join(closer).join("fig10.svg").exists());
    }
    let html = fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(html.matches("<svg").count(), FIGURES.len());
    for figure in FIGURES {
        assert!(
            html.contains(&format!("<figure id=\"{figure}\">")),
            "{figure}"
        );
    }

    assert_eq!(report["runs"], 12);
    assert_eq!(report["seed"], 1);
    assert_eq!(report["paper_length"], false);
    assert!(md.contains("**Shortened run:**"));
    assert!(md.contains(report["command"].as_str().unwrap()));
    let checksum = report["affordances"]["checksum"].as_str().unwrap();
    assert!(md.contains(&format!("`{checksum}`")), "affordances");
    for r in readings {
        let checksum = r["trainer"]["checksum"].as_str().unwrap();
        assert!(md.contains(&format!("`{checksum}`")), "{}", r["reading"]);
        assert!(
            r["trainer"]["detail"]
                .as_str()
                .unwrap()
                .contains(&format!("{} reading", r["reading"].as_str().unwrap()))
        );
    }
    // The two readings' trainers differ: each is trained under its reading.
    assert_ne!(
        readings[0]["trainer"]["checksum"],
        readings[1]["trainer"]["checksum"]
    );

    let mut checked = 0;
    for (r, reading) in readings.iter().zip(READINGS) {
        let data_dir = out.join(reading).join("data");
        // The library's one computation of the findings, run again on the files, agrees...
        let measured = irlab::reproduce::findings::measure(&data_dir).unwrap();
        assert_close(
            &serde_json::to_value(&measured).unwrap(),
            &r["findings"],
            &format!("{reading} findings"),
        );
        // ...and so does this test's own reading of the definitions, number by number, in the
        // JSON and in the Markdown, where the readings stand side by side.
        let data: BTreeMap<&str, _> = EXPERIMENTS
            .iter()
            .map(|&name| (name, episodes(&data_dir.join(name))))
            .collect();
        for figure in r["findings"]["figures"].as_array().unwrap() {
            let experiment = figure["experiment"].as_str().unwrap();
            let shown = figure["episodes"].as_u64().unwrap() as u32;
            let title = figure["title"].as_str().unwrap();
            for measure in figure["measures"].as_array().unwrap() {
                let key = measure["key"].as_str().unwrap();
                let unit = measure["unit"].as_str().unwrap();
                let description = measure["description"].as_str().unwrap();
                for cell in measure["cells"].as_array().unwrap() {
                    let curve = cell["curve"].as_str().unwrap();
                    let point = cell["point"].as_u64().unwrap() as u32;
                    let rows = &data[experiment][&point][..shown as usize];
                    let expected = recompute(key, rows);
                    let value = cell["value"].as_f64();
                    assert!(
                        same(value, expected),
                        "{reading}: {title} / {key} / {curve}: report {value:?}, CSV {expected:?}"
                    );
                    let text = format(unit, expected, shown);
                    assert_eq!(cell["text"].as_str().unwrap(), text, "{key}");
                    let (header, row) = markdown_row(&md, title, description, curve);
                    let column = header.iter().position(|h| h == reading).unwrap();
                    assert_eq!(row[column], text, "report.md: {title} / {description}");
                    checked += 1;
                }
            }
        }
        for ordering in r["findings"]["orderings"].as_array().unwrap() {
            let experiment = ordering["experiment"].as_str().unwrap();
            for side in [&ordering["lower"], &ordering["higher"]] {
                let (Some(curve), Some(key)) = (side["curve"].as_str(), side["key"].as_str())
                else {
                    continue;
                };
                let figure = r["findings"]["figures"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|f| {
                        f["experiment"] == experiment
                            && f["curves"].as_array().unwrap().iter().any(|c| c == curve)
                    })
                    .unwrap();
                let point = figure["measures"][0]["cells"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["curve"] == curve)
                    .unwrap()["point"]
                    .as_u64()
                    .unwrap() as u32;
                let expected = recompute(key, &data[experiment][&point]);
                assert!(
                    same(side["value"].as_f64(), expected),
                    "{reading}: {}: {key} of {curve}",
                    ordering["statement"]
                );
            }
        }

        // The sweep files are real sweep files: valid by the published schema, and they plan
        // to the points that were run, under their reading.
        let schema: Value = serde_json::from_str(
            &fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas/sweep.schema.json"),
            )
            .unwrap(),
        )
        .unwrap();
        let validator = jsonschema::validator_for(&schema).unwrap();
        for name in EXPERIMENTS {
            let path = out.join(reading).join(format!("sweeps/{name}.toml"));
            let table: toml::Table = toml::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
            let errors: Vec<String> = validator
                .iter_errors(&serde_json::to_value(&table).unwrap())
                .map(|e| e.to_string())
                .collect();
            assert!(errors.is_empty(), "{name}: {errors:?}");
            let plan = irlab::sweep::plan::load(&path).unwrap();
            assert_eq!(plan.runs, 12);
            assert_eq!(plan.points.len(), data[name].len(), "{name}");
            assert!(
                plan.points.iter().all(|p| p.spec.reading.name() == reading),
                "{name}"
            );
        }
    }
    assert!(checked > 200, "only {checked} numbers checked");

    // The comparison is computed from the numbers: this test's own count of the orderings that
    // hold and its own distances of the headline numbers decide the closer reading.
    let scores: Vec<(usize, f64)> = readings
        .iter()
        .map(|r| {
            let holding = r["findings"]["orderings"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|o| o["verdict"] == "holds")
                .count();
            let headlines = report["comparison"]["headlines"].as_array().unwrap();
            let distances: Vec<f64> = headlines
                .iter()
                .map(|h| {
                    let figure = r["findings"]["figures"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|f| f["id"] == h["figure"])
                        .unwrap();
                    let value = figure["measures"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|m| m["key"] == h["key"])
                        .unwrap()["cells"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|c| c["curve"] == h["curve"])
                        .unwrap()["value"]
                        .as_f64();
                    distance(value, h["paper"].as_f64().unwrap())
                })
                .collect();
            (
                holding,
                distances.iter().sum::<f64>() / distances.len() as f64,
            )
        })
        .collect();
    for (score, r) in scores
        .iter()
        .zip(report["comparison"]["scores"].as_array().unwrap())
    {
        assert_eq!(score.0 as u64, r["orderings_holding"].as_u64().unwrap());
        assert!(same(Some(score.1), r["headline_distance"].as_f64()));
    }
    let best = if (scores[0].0, -scores[0].1) >= (scores[1].0, -scores[1].1) {
        READINGS[0]
    } else {
        READINGS[1]
    };
    assert_eq!(closer, best);
    assert!(
        md.contains(&format!("**The {closer} reading is closer to the paper:**")),
        "{md}"
    );
}

/// Half-width bounds and means over a window, from the CSV's own `ci95_steps`.
fn window_actions(rows: &[EpisodeRow], a: usize, b: usize) -> (f64, f64) {
    let w = &rows[a - 1..b];
    (
        mean(w.iter().map(|r| r.mean_steps)),
        mean(w.iter().map(|r| r.ci95_steps.unwrap())),
    )
}

#[test]
fn at_full_size_the_papers_orderings_hold() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("repro");
    let run = reproduce(&out, &[]);
    assert!(run.status.success(), "{}", stderr(&run));
    let report: Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["paper_length"], true);

    for (r, reading) in report["readings"].as_array().unwrap().iter().zip(READINGS) {
        let data = |name: &str| episodes(&out.join(reading).join("data").join(name));

        // Fig. 10: aff beats rl on success (last 50 episodes) and on actions per success
        // (last 100), by more than the 95 % margins: standard errors from the runs.
        let base = data("baseline");
        let (rl, aff) = (&base[&0], &base[&1]);
        assert_eq!((rl.len(), rl[0].runs), (1000, 100));
        let success = |rows: &[EpisodeRow]| {
            let w = &rows[950..];
            let p = mean(w.iter().map(|r| r.success_rate));
            let se = mean(
                w.iter()
                    .map(|r| (r.success_rate * (1.0 - r.success_rate) / 99.0).sqrt()),
            );
            (p, 1.99 * se)
        };
        let ((p_rl, m_rl), (p_aff, m_aff)) = (success(rl), success(aff));
        assert!(
            p_aff - m_aff > p_rl + m_rl,
            "{reading}: success: aff {p_aff} ± {m_aff}, rl {p_rl} ± {m_rl}"
        );
        let (steps_rl, h_rl) = window_actions(rl, 901, 1000);
        let (steps_aff, h_aff) = window_actions(aff, 901, 1000);
        let per_success_rl_low = (steps_rl - h_rl) / (p_rl + m_rl);
        let per_success_aff_high = (steps_aff + h_aff) / (p_aff - m_aff);
        assert!(
            per_success_aff_high < per_success_rl_low,
            "{reading}: actions per success: aff ≤ {per_success_aff_high}, rl ≥ {per_success_rl_low}"
        );

        // Fig. 13, 15: L = 0.9 and C = 0.9 (point 4) beat 0.1 (point 0) over episodes 1–10.
        for name in ["feedback", "consistency"] {
            let d = data(name);
            let (good, good_h) = window_actions(&d[&4], 1, 10);
            let (poor, poor_h) = window_actions(&d[&0], 1, 10);
            assert!(
                good + good_h < poor - poor_h,
                "{reading}: {name}: 0.9 {good} ± {good_h}, 0.1 {poor} ± {poor_h}"
            );
        }

        // The report says the same.
        let verdict = |statement: &str| {
            r["findings"]["orderings"]
                .as_array()
                .unwrap()
                .iter()
                .find(|o| o["statement"] == statement)
                .unwrap_or_else(|| panic!("no ordering {statement}"))["verdict"]
                .clone()
        };
        for statement in [
            "aff has a higher moving-average success rate than rl at the last episode",
            "aff spends fewer actions per success than rl over the last 100 episodes",
            "L = 0.9 needs fewer actions than L = 0.1 over episodes 1–10",
            "C = 0.9 needs fewer actions than C = 0.1 over episodes 1–10",
            // Decaying feedback: with enough advice at the start, actions rise as it fades,
            // then fall again.
            "L0 = 0.9: more actions over episodes 21–30 than over episodes 1–5",
            "L0 = 0.9: fewer actions over the last 10 episodes than over episodes 21–30",
        ] {
            assert_eq!(verdict(statement), "holds", "{reading}: {statement}");
        }
    }

    // The authors reading reproduces the paper's published curves (SPEC.md §2b): rl succeeds
    // about a third of the time at the end, never before episode 250, aff's first episode
    // takes about 100 actions, and most orderings hold. Binomial standard error of rl's
    // success over 100 runs × 100 episodes is below 1.5 points: the bounds are > 6 SE wide.
    let authors = &report["readings"][0];
    assert_eq!(authors["reading"], "authors");
    let value = |key: &str, curve: &str| {
        authors["findings"]["figures"][0]["measures"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["key"] == key)
            .unwrap()["cells"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["curve"] == curve)
            .unwrap()["value"]
            .as_f64()
    };
    let success = value("success_rate_last_100", "rl").unwrap();
    assert!((0.20..=0.45).contains(&success), "rl success {success}");
    let first = value("first_success", "rl").unwrap();
    assert!(first > 250.0, "first rl success at episode {first}");
    let actions = value("mean_actions_1_1", "aff").unwrap();
    assert!(
        (85.0..=120.0).contains(&actions),
        "aff episode 1: {actions}"
    );
    let holding = authors["findings"]["orderings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["verdict"] == "holds")
        .count();
    assert!(holding >= 28, "{holding} of 32 orderings hold");
    // The text reading stays far from it (4 % in SPEC.md §2b's independent measurement).
    let text = &report["readings"][1];
    let text_success = text["findings"]["figures"][0]["measures"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["key"] == "success_rate_last_100")
        .unwrap()["cells"][0]["value"]
        .as_f64()
        .unwrap();
    assert!(
        text_success < success - 0.1,
        "text {text_success}, authors {success}"
    );
    assert_eq!(report["comparison"]["closer"], "authors");
}

#[test]
fn a_non_empty_out_is_refused_without_force() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("taken");
    fs::create_dir(&out).unwrap();
    fs::write(out.join("notes.txt"), "mine").unwrap();
    assert_refused(&["reproduce", "--out", out.to_str().unwrap()], &["--force"]);
    assert!(!out.join("authors").exists());

    let forced = reproduce(
        &out,
        &[
            "--force",
            "--runs",
            "3",
            "--baseline-episodes",
            "10",
            "--irl-episodes",
            "10",
        ],
    );
    assert!(forced.status.success(), "{}", stderr(&forced));
    assert!(out.join("report.md").is_file());
    // Only what reproduce writes is replaced.
    assert_eq!(fs::read_to_string(out.join("notes.txt")).unwrap(), "mine");
}

#[test]
fn test_only_options_stay_out_of_the_help() {
    let help = irlab(&["reproduce", "--help"]);
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(text.contains("--runs"), "{text}");
    assert!(!text.contains("episodes"), "{text}");
}
