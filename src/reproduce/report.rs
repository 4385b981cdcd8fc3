//! The reproduction report in three forms from one record: `report.json` (every number, for
//! machines and tests), `report.md` and `report.html` (a standalone page with the figures
//! inline). The Markdown and HTML are rendered from the same blocks, so they say the same.

use super::compare::Comparison;
use super::findings::{Findings, OrderingCheck, Side, Unit, Verdict};
use serde::{Deserialize, Serialize};

/// Where an input came from and what making it cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    pub source: String,
    pub checksum: Option<String>,
    pub detail: Option<String>,
    pub seconds: f64,
}

/// The learned affordances against the task's rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskCheck {
    /// (state, action) pairs the model affords that fail in the task.
    pub afforded_but_failing: u32,
    /// Pairs that work in the task but the model forbids.
    pub forbidden_but_working: u32,
    pub pairs: u32,
}

/// One experiment as run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentRecord {
    pub name: String,
    pub description: String,
    /// Relative to the output directory.
    pub sweep_file: String,
    pub data_dir: String,
    pub curves: Vec<String>,
    pub runs: u64,
    pub episodes: u32,
    pub env_steps: u64,
    pub seconds: f64,
    /// The command that reruns just this sweep.
    pub rerun: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Training (or loading from the cache) the affordance model.
    pub affordances: f64,
    /// Both readings' trainers.
    pub trainer: f64,
    /// All sweeps (each one's time is in its `ExperimentRecord`).
    pub sweeps: f64,
    /// Reading the data back, computing the findings and drawing the figures.
    pub figures: f64,
    /// Everything up to writing the report.
    pub total: f64,
}

/// One reading of the paper as run (SPEC.md §2b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadingReport {
    /// `authors` or `text`.
    pub reading: String,
    /// Its sweep files and data, relative to the output directory (`READING/`).
    pub dir: String,
    /// Where its figures are, relative to the output directory: `""` for the closer reading's
    /// (the output directory itself), `READING/` for the other's.
    pub figures_dir: String,
    /// The default trainer, trained under this reading.
    pub trainer: InputRecord,
    pub experiments: Vec<ExperimentRecord>,
    pub findings: Findings,
}

/// Everything `report.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub irlab_version: String,
    pub command: String,
    pub runs: u64,
    pub seed: u64,
    pub workers: usize,
    /// Whether the experiments have the paper's lengths (1000 and 100 episodes).
    pub paper_length: bool,
    /// The learned affordance model, shared by both readings, and its masks against the task.
    pub affordances: InputRecord,
    pub masks: MaskCheck,
    /// Authors first, then text.
    pub readings: Vec<ReadingReport>,
    pub comparison: Comparison,
    pub timings: Timings,
}

impl Report {
    /// The reading closer to the paper.
    pub fn closer(&self) -> &ReadingReport {
        self.readings
            .iter()
            .find(|r| r.reading == self.comparison.closer)
            .expect("the closer reading is one of the readings")
    }
}

/// A piece of the document; inline text uses Markdown's `**bold**`, `` `code` `` and
/// `[text](link)`, which the HTML rendering translates.
pub enum Block {
    Heading(u8, String),
    Paragraph(String),
    List(Vec<String>),
    /// Header, rows; columns after the first are right-aligned when `numeric`.
    Table {
        header: Vec<String>,
        rows: Vec<Vec<String>>,
        numeric: bool,
    },
    Code(String),
    /// An SVG figure: id (file stem) and caption.
    Figure(String, String),
}

fn seconds(s: f64) -> String {
    if s < 0.1 {
        format!("{:.1} ms", s * 1000.0)
    } else {
        format!("{s:.2} s")
    }
}

pub fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

fn side_text(side: &Side, unit: Unit) -> String {
    let bound =
        |v: Option<f64>, open: &str| v.map_or(open.to_string(), |v| unit.format(Some(v), 0));
    match (side.value, side.curve.is_some()) {
        (Some(v), true) => format!(
            "{} [{}, {}]",
            unit.format(Some(v), 0),
            bound(side.low, "−∞"),
            bound(side.high, "∞")
        ),
        (Some(v), false) => unit.format(Some(v), 0),
        (None, _) => "—".into(),
    }
}

/// The unit an ordering compares, from the key of its measured side.
fn ordering_unit(check: &OrderingCheck) -> Unit {
    let key = check
        .lower
        .key
        .as_deref()
        .or(check.higher.key.as_deref())
        .unwrap_or("");
    if key.contains("reward") {
        Unit::Reward
    } else if key.contains("success") && !key.contains("actions") {
        Unit::Rate
    } else {
        Unit::Actions
    }
}

fn verdict_text(v: Verdict) -> String {
    match v {
        Verdict::Holds => "**holds**".into(),
        other => format!("**{}**", other.describe()),
    }
}

fn blocks(report: &Report) -> Vec<Block> {
    let mut b = Vec::new();
    let names: Vec<&str> = report.readings.iter().map(|r| r.reading.as_str()).collect();
    let closer = report.closer();
    b.push(Block::Heading(
        1,
        "Reproducing Cruz et al. (2016): interactive RL with contextual affordances".into(),
    ));
    b.push(Block::Paragraph(format!(
        "The experiments of SPEC.md §4 (the paper's Fig. 10–17) on the table-cleaning task, measured by irlab {} under {} of the paper (SPEC.md §2b): the **text** reading (Q starts in [0, 1); failure is a SARSA update toward −1) and the **authors** reading (the authors' implementation: Q starts in [0, 0.01); failure sets Q(s, a) to −0.1). Every curve is the mean of **{} independent runs** per episode; every point of every experiment uses **seed {}**, so all curves share random numbers and differ by method and reading only. Sweeps ran on {} worker processes.",
        report.irlab_version,
        if names.len() == 1 {
            "one reading".to_string()
        } else {
            "two readings".to_string()
        },
        report.runs,
        report.seed,
        report.workers
    )));
    if !report.paper_length {
        let base = closer.experiments.iter().find(|e| e.name == "baseline");
        let irl = closer.experiments.iter().find(|e| e.name == "feedback");
        b.push(Block::Paragraph(format!(
            "**Shortened run:** the baseline has {} episodes and the interactive experiments {} (the paper's are 1000 and 100); its numbers are not comparable with the paper's.",
            base.map_or(0, |e| e.episodes),
            irl.map_or(0, |e| e.episodes)
        )));
    }
    b.push(Block::Paragraph("Rerun everything with:".into()));
    b.push(Block::Code(report.command.clone()));

    let c = &report.comparison;
    b.push(Block::Heading(
        2,
        "Which reading is closer to the paper".into(),
    ));
    b.push(Block::Paragraph(format!(
        "**The {} reading is closer to the paper:** {}. A reading is closer when more of the paper's orderings hold; when as many hold, when its headline numbers of Fig. 10–12 are nearer the paper's (distance |measured − paper| / (|measured| + |paper|), 0 when equal, 1 when not measured, averaged). Its figures are in this directory; the other reading's are in its own directory.",
        c.closer, c.reason
    )));
    b.push(Block::Table {
        header: [
            "reading",
            "orderings that hold",
            "mean distance of the headline numbers",
            "figures",
            "sweeps and data",
        ]
        .map(String::from)
        .to_vec(),
        rows: c
            .scores
            .iter()
            .map(|s| {
                let r = report.readings.iter().find(|r| r.reading == s.reading);
                let figures = r.map_or(String::new(), |r| {
                    if r.figures_dir.is_empty() {
                        "this directory".into()
                    } else {
                        format!("[{0}]({0})", r.figures_dir)
                    }
                });
                vec![
                    s.reading.clone(),
                    format!("{} of {}", s.orderings_holding, s.orderings),
                    format!("{:.3}", s.headline_distance),
                    figures,
                    r.map_or(String::new(), |r| format!("[{0}]({0})", r.dir)),
                ]
            })
            .collect(),
        numeric: false,
    });
    let mut header = vec!["the paper says".to_string(), "paper".to_string()];
    header.extend(names.iter().map(|n| format!("{n} (distance)")));
    b.push(Block::Table {
        header,
        rows: c
            .headlines
            .iter()
            .map(|h| {
                let mut row = vec![
                    format!("{} ({}, `{}`)", cell(&h.claim), h.figure, h.key),
                    h.paper_text.clone(),
                ];
                row.extend(
                    h.values
                        .iter()
                        .map(|v| format!("{} ({:.2})", cell(&v.text), v.distance)),
                );
                row
            })
            .collect(),
        numeric: true,
    });

    b.push(Block::Heading(2, "Inputs".into()));
    let input_row = |name: &str, r: &InputRecord| {
        vec![
            name.to_string(),
            cell(&r.source),
            r.checksum.as_ref().map_or("—".into(), |c| format!("`{c}`")),
            cell(r.detail.as_deref().unwrap_or("")),
            seconds(r.seconds),
        ]
    };
    let mut rows = vec![input_row("affordance model", &report.affordances)];
    for r in &report.readings {
        rows.push(input_row(
            &format!("trainer, {} reading", r.reading),
            &r.trainer,
        ));
    }
    b.push(Block::Table {
        header: ["input", "source", "checksum", "how it was made", "time"]
            .map(String::from)
            .to_vec(),
        rows,
        numeric: false,
    });
    let m = &report.masks;
    b.push(Block::Paragraph(format!(
        "The learned affordances against the task's rules, over all {} (state, action) pairs: {} afforded pairs fail in the task, {} working pairs are forbidden.",
        m.pairs, m.afforded_but_failing, m.forbidden_but_working
    )));

    b.push(Block::Heading(2, "Experiments".into()));
    b.push(Block::Table {
        header: [
            "reading",
            "experiment",
            "sweep file",
            "data",
            "curves",
            "runs × episodes",
            "env-steps",
            "time",
        ]
        .map(String::from)
        .to_vec(),
        rows: report
            .readings
            .iter()
            .flat_map(|r| {
                r.experiments.iter().map(|e| {
                    vec![
                        r.reading.clone(),
                        e.name.clone(),
                        format!("[{0}]({0})", e.sweep_file),
                        format!("[{0}]({0})", e.data_dir),
                        e.curves.join(", "),
                        format!("{} × {}", e.runs, e.episodes),
                        e.env_steps.to_string(),
                        seconds(e.seconds),
                    ]
                })
            })
            .collect(),
        numeric: false,
    });
    b.push(Block::Paragraph(
        "Each data directory holds the sweep's `episodes.csv` (one row per point and episode), `points.csv` (the parameters of each point), `sweep.toml` and `manifest.toml`. `scripts/plot.py` in the irlab repository re-plots Fig. 13 from them with matplotlib. Rerun one sweep with:".into(),
    ));
    b.push(Block::Code(
        report
            .readings
            .iter()
            .flat_map(|r| r.experiments.iter().map(|e| e.rerun.clone()))
            .collect::<Vec<_>>()
            .join("\n"),
    ));

    b.push(Block::Heading(2, "The paper's orderings".into()));
    b.push(Block::Paragraph(
        "Each check compares two numbers of a run with their 95 % intervals in brackets (an interval of a mean over several episodes is the mean of the per-episode intervals, an upper bound). An ordering **holds** when it goes the paper's way and the intervals do not overlap.".into(),
    ));
    b.push(ordering_table(&report.readings));

    let first = &report.readings[0];
    for (f, figure) in first.findings.figures.iter().enumerate() {
        b.push(Block::Heading(2, figure.title.clone()));
        b.push(Block::Figure(
            figure.id.clone(),
            format!("{} ({} reading)", figure.title, closer.reading),
        ));
        for r in report.readings.iter().filter(|r| !r.figures_dir.is_empty()) {
            b.push(Block::Paragraph(format!(
                "The same figure under the {} reading: [{1}{2}.svg]({1}{2}.svg).",
                r.reading, r.figures_dir, figure.id
            )));
        }
        b.push(Block::Paragraph(format!("**Paper:** {}", figure.paper)));
        let mut header = vec!["measure".to_string(), "curve".to_string()];
        header.extend(names.iter().map(|n| n.to_string()));
        let mut rows = Vec::new();
        for (m, measure) in figure.measures.iter().enumerate() {
            for (k, cell0) in measure.cells.iter().enumerate() {
                let mut row = vec![cell(&measure.description), cell(&cell0.curve)];
                row.extend(
                    report
                        .readings
                        .iter()
                        .map(|r| cell(&r.findings.figures[f].measures[m].cells[k].text)),
                );
                rows.push(row);
            }
        }
        b.push(Block::Table {
            header,
            rows,
            numeric: true,
        });
        for r in &report.readings {
            let remarks = &r.findings.figures[f].remarks;
            if !remarks.is_empty() {
                b.push(Block::Paragraph(format!(
                    "**The {} reading against the paper:**",
                    r.reading
                )));
                b.push(Block::List(remarks.clone()));
            }
        }
        let checks: Vec<String> = first
            .findings
            .orderings
            .iter()
            .enumerate()
            .filter(|(_, o)| o.figure == figure.id)
            .map(|(i, o)| {
                let unit = ordering_unit(o);
                let per_reading: Vec<String> = report
                    .readings
                    .iter()
                    .map(|r| {
                        let o = &r.findings.orderings[i];
                        format!(
                            "{}: {} vs {} — {}",
                            r.reading,
                            side_text(&o.lower, unit),
                            side_text(&o.higher, unit),
                            verdict_text(o.verdict)
                        )
                    })
                    .collect();
                format!("{}: {}", o.statement, per_reading.join("; "))
            })
            .collect();
        if !checks.is_empty() {
            b.push(Block::Paragraph("**Orderings:**".into()));
            b.push(Block::List(checks));
        }
    }

    b.push(Block::Heading(2, "Timings".into()));
    let t = &report.timings;
    let mut rows = vec![
        vec![
            "affordance model (train or load from the cache)".to_string(),
            seconds(t.affordances),
        ],
        vec!["trainers".into(), seconds(t.trainer)],
    ];
    rows.extend(report.readings.iter().flat_map(|r| {
        r.experiments.iter().map(|e| {
            vec![
                format!("sweep {}, {} reading", e.name, r.reading),
                seconds(e.seconds),
            ]
        })
    }));
    rows.push(vec!["all sweeps".into(), seconds(t.sweeps)]);
    rows.push(vec![
        "findings and figures (read the CSVs, compute, draw)".into(),
        seconds(t.figures),
    ]);
    rows.push(vec![
        "total, before writing the report".into(),
        seconds(t.total),
    ]);
    b.push(Block::Table {
        header: vec!["part".into(), "wall time".into()],
        rows,
        numeric: true,
    });
    b
}

/// Every ordering, each reading's numbers and verdict side by side.
fn ordering_table(readings: &[ReadingReport]) -> Block {
    let mut header: Vec<String> = ["figure", "paper", "checked here"]
        .map(String::from)
        .to_vec();
    for r in readings {
        header.push(format!("{}: lower", r.reading));
        header.push(format!("{}: higher", r.reading));
        header.push(format!("{}: verdict", r.reading));
    }
    let first = &readings[0].findings.orderings;
    Block::Table {
        header,
        rows: first
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let unit = ordering_unit(o);
                let mut row = vec![o.figure.clone(), cell(&o.claim), cell(&o.statement)];
                for r in readings {
                    let o = &r.findings.orderings[i];
                    row.push(side_text(&o.lower, unit));
                    row.push(side_text(&o.higher, unit));
                    row.push(verdict_text(o.verdict));
                }
                row
            })
            .collect(),
        numeric: false,
    }
}

/// `report.md`.
pub fn markdown(report: &Report) -> String {
    markdown_of(blocks(report))
}

/// A document as Markdown.
pub fn markdown_of(blocks: Vec<Block>) -> String {
    let mut out = String::new();
    for block in blocks {
        match block {
            Block::Heading(level, text) => {
                out.push_str(&format!("{} {text}\n\n", "#".repeat(level as usize)))
            }
            Block::Paragraph(text) => out.push_str(&format!("{text}\n\n")),
            Block::List(items) => {
                for item in items {
                    out.push_str(&format!("- {item}\n"));
                }
                out.push('\n');
            }
            Block::Table {
                header,
                rows,
                numeric,
            } => {
                out.push_str(&format!("| {} |\n", header.join(" | ")));
                let rule: Vec<&str> = (0..header.len())
                    .map(|i| if numeric && i > 0 { "---:" } else { "---" })
                    .collect();
                out.push_str(&format!("|{}|\n", rule.join("|")));
                for row in rows {
                    out.push_str(&format!("| {} |\n", row.join(" | ")));
                }
                out.push('\n');
            }
            Block::Code(text) => out.push_str(&format!("```\n{text}\n```\n\n")),
            Block::Figure(id, caption) => out.push_str(&format!("![{caption}]({id}.svg)\n\n")),
        }
    }
    out
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Inline Markdown (bold, code, links) to HTML, escaping everything else.
fn inline_html(text: &str) -> String {
    let text = text.replace("\\|", "|");
    let mut out = String::new();
    let mut rest = text.as_str();
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix("**")
            && let Some(end) = after.find("**")
        {
            out.push_str(&format!("<strong>{}</strong>", inline_html(&after[..end])));
            rest = &after[end + 2..];
        } else if let Some(after) = rest.strip_prefix('`')
            && let Some(end) = after.find('`')
        {
            out.push_str(&format!("<code>{}</code>", escape(&after[..end])));
            rest = &after[end + 1..];
        } else if let Some(after) = rest.strip_prefix('[')
            && let Some(mid) = after.find("](")
            && let Some(end) = after[mid..].find(')')
        {
            let (label, link) = (&after[..mid], &after[mid + 2..mid + end]);
            out.push_str(&format!(
                "<a href=\"{}\">{}</a>",
                escape(link),
                escape(label)
            ));
            rest = &after[mid + end + 1..];
        } else {
            let ch = rest.chars().next().expect("not empty");
            out.push_str(&escape(&ch.to_string()));
            rest = &rest[ch.len_utf8()..];
        }
    }
    out
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;max-width:1060px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}\
table{border-collapse:collapse;margin:0.8em 0;font-size:0.92em}th,td{border:1px solid #ccc;padding:0.25em 0.6em;vertical-align:top}\
th{background:#f3f3f3}td.n{text-align:right;white-space:nowrap}code,pre{background:#f6f6f6;font-size:0.9em}\
pre{padding:0.6em;overflow-x:auto}figure{margin:1em 0}figure svg{max-width:100%;height:auto;border:1px solid #eee}";

/// `report.html`: one file, the figures inline. `svg(id)` gives a figure's SVG text.
pub fn html(report: &Report, svg: impl Fn(&str) -> String) -> String {
    html_of("irlab reproduction report", blocks(report), svg)
}

/// A document as one HTML page titled `title`, the figures inline.
pub fn html_of(title: &str, blocks: Vec<Block>, svg: impl Fn(&str) -> String) -> String {
    let mut out = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(title)
    );
    for block in blocks {
        match block {
            Block::Heading(level, text) => {
                out.push_str(&format!("<h{level}>{}</h{level}>\n", inline_html(&text)))
            }
            Block::Paragraph(text) => out.push_str(&format!("<p>{}</p>\n", inline_html(&text))),
            Block::List(items) => {
                out.push_str("<ul>\n");
                for item in items {
                    out.push_str(&format!("<li>{}</li>\n", inline_html(&item)));
                }
                out.push_str("</ul>\n");
            }
            Block::Table {
                header,
                rows,
                numeric,
            } => {
                out.push_str("<table>\n<tr>");
                for h in &header {
                    out.push_str(&format!("<th>{}</th>", inline_html(h)));
                }
                out.push_str("</tr>\n");
                for row in rows {
                    out.push_str("<tr>");
                    for (i, c) in row.iter().enumerate() {
                        let class = if numeric && i > 0 { " class=\"n\"" } else { "" };
                        out.push_str(&format!("<td{class}>{}</td>", inline_html(c)));
                    }
                    out.push_str("</tr>\n");
                }
                out.push_str("</table>\n");
            }
            Block::Code(text) => out.push_str(&format!("<pre>{}</pre>\n", escape(&text))),
            Block::Figure(id, caption) => {
                let text = svg(&id);
                // The XML declaration may not stand inside an HTML document.
                let body = text
                    .find("<svg")
                    .map_or(text.as_str(), |start| &text[start..]);
                out.push_str(&format!(
                    "<figure id=\"{id}\">\n{body}\n<figcaption>{}</figcaption>\n</figure>\n",
                    escape(&caption)
                ));
            }
        }
    }
    out.push_str("</body>\n</html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inline_markdown_becomes_escaped_html() {
        assert_eq!(
            inline_html("**a** `b<c` [d](e.svg) x<y \\| z"),
            "<strong>a</strong> <code>b&lt;c</code> <a href=\"e.svg\">d</a> x&lt;y | z"
        );
    }
}
