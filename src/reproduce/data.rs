//! Reading a finished sweep back from its files (`points.csv`, `episodes.csv`) as the curves of
//! a paper experiment. Figures and findings are computed from these files, not from memory, so
//! anyone holding `DIR/data` can recompute every number of the report.

use super::experiments::{Curve, PaperExperiment};
use crate::sweep::coordinator::{EPISODES, POINTS};
use anyhow::{Context, bail, ensure};
use irlab_schemas::rows::EpisodeRow;
use std::collections::BTreeMap;
use std::path::Path;

/// The per-episode rows of every curve of one experiment, in the experiment's curve order.
#[derive(Debug, Clone)]
pub struct ExperimentData {
    pub experiment: PaperExperiment,
    /// `rows[i]` belongs to `experiment.curves[i]`; episode `e` is `rows[i][e - 1]`.
    pub rows: Vec<Vec<EpisodeRow>>,
}

impl ExperimentData {
    /// Reads `dir` (a sweep's output directory) and checks that its points are the
    /// experiment's curves.
    pub fn load(experiment: &PaperExperiment, dir: &Path) -> anyhow::Result<ExperimentData> {
        check_points(experiment, &dir.join(POINTS))?;
        let path = dir.join(EPISODES);
        let mut by_point = read_episodes(&path)?;
        let mut rows = Vec::new();
        for curve in &experiment.curves {
            let curve_rows = by_point.remove(&curve.point).unwrap_or_default();
            ensure!(
                curve_rows.len() == experiment.episodes as usize
                    && curve_rows
                        .iter()
                        .enumerate()
                        .all(|(i, r)| r.episode as usize == i + 1),
                "{}: point {} ({}) has {} rows, expected episodes 1 to {} in order",
                path.display(),
                curve.point,
                curve.label,
                curve_rows.len(),
                experiment.episodes
            );
            rows.push(curve_rows);
        }
        if let Some(point) = by_point.keys().next() {
            bail!(
                "{}: point {point} is not a curve of experiment {}",
                path.display(),
                experiment.name
            );
        }
        Ok(ExperimentData {
            experiment: experiment.clone(),
            rows,
        })
    }

    /// The rows of the curve labelled `label`.
    pub fn curve(&self, label: &str) -> (&Curve, &[EpisodeRow]) {
        let i = self
            .experiment
            .curves
            .iter()
            .position(|c| c.label == label)
            .unwrap_or_else(|| panic!("no curve {label} in {}", self.experiment.name));
        (&self.experiment.curves[i], &self.rows[i])
    }

    /// The runs behind every row (the same for every curve of a sweep).
    pub fn runs(&self) -> u64 {
        self.rows
            .first()
            .and_then(|r| r.first())
            .map_or(0, |r| r.runs)
    }
}

/// `episodes.csv` of a sweep: a `point` column, then the columns of `EpisodeRow`.
fn read_episodes(path: &Path) -> anyhow::Result<BTreeMap<u32, Vec<EpisodeRow>>> {
    read_by_point(path)
}

/// A CSV file of a sweep (`episodes.csv`, `summary.csv`, `evals.csv`): a `point` column, then
/// the columns of `T`; its rows by point, in file order.
pub fn read_by_point<T: serde::de::DeserializeOwned>(
    path: &Path,
) -> anyhow::Result<BTreeMap<u32, Vec<T>>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let headers = reader.headers()?.clone();
    ensure!(
        headers.get(0) == Some("point"),
        "{}: the first column is not `point`",
        path.display()
    );
    let row_headers: csv::StringRecord = headers.iter().skip(1).collect();
    let mut by_point: BTreeMap<u32, Vec<T>> = BTreeMap::new();
    for (line, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("reading {}", path.display()))?;
        let point: u32 = record[0]
            .parse()
            .with_context(|| format!("{} row {}: point", path.display(), line + 1))?;
        let rest: csv::StringRecord = record.iter().skip(1).collect();
        let row: T = rest
            .deserialize(Some(&row_headers))
            .with_context(|| format!("{} row {}", path.display(), line + 1))?;
        by_point.entry(point).or_default().push(row);
    }
    Ok(by_point)
}

/// Refuses data whose `points.csv` does not describe the experiment's curves: figures would
/// put the wrong names on them.
fn check_points(experiment: &PaperExperiment, path: &Path) -> anyhow::Result<()> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let headers = reader.headers()?.clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (point, method, episodes) = (column("point")?, column("method")?, column("episodes")?);
    let (feedback, consistency, decay) = (
        column("feedback")?,
        column("consistency")?,
        column("decay")?,
    );
    let number = |text: &str| -> anyhow::Result<Option<f64>> {
        Ok(if text.is_empty() {
            None
        } else {
            Some(text.parse()?)
        })
    };
    let mut seen = 0;
    for record in reader.records() {
        let record = record?;
        let id: u32 = record[point].parse()?;
        let Some(curve) = experiment.curves.iter().find(|c| c.point == id) else {
            bail!(
                "{}: point {id} is not a curve of {}",
                path.display(),
                experiment.name
            );
        };
        let found = (
            &record[method],
            record[episodes].parse::<u32>()?,
            number(&record[feedback])?,
            number(&record[consistency])?,
            number(&record[decay])?,
        );
        let expected = (
            curve.method.name(),
            experiment.episodes,
            curve.feedback,
            curve.consistency,
            curve.decay,
        );
        ensure!(
            found == expected,
            "{}: point {id} is {found:?}, but curve {} of {} is {expected:?}",
            path.display(),
            curve.label,
            experiment.name
        );
        seen += 1;
    }
    ensure!(
        seen == experiment.curves.len(),
        "{}: {seen} points, expected {}",
        path.display(),
        experiment.curves.len()
    );
    Ok(())
}
