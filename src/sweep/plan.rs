//! Sweep files (TOML) and the checked, expanded plan made from them before any process starts.
//!
//! ```toml
//! name = "consistency"
//! runs = 100          # independent runs per point
//! episodes = 100
//! seed = 1            # every point uses this seed (common random numbers across points)
//! [params]            # base values for every point; any `irlab run` parameter
//! method = "irl"
//! feedback = 0.5
//! [grid]              # Cartesian product of these lists, first key slowest
//! consistency = [0.1, 0.3, 0.5, 0.7, 0.9]
//! [[points]]          # explicit points after the grid's, each over [params]
//! consistency = 1.0
//! ```
//!
//! Every mistake — unknown key, wrong type, value out of range — is reported with the file, line
//! and column of the offending text.

use crate::engine::Method;
use crate::inputs::{AffordanceChoice, TrainerChoice};
use crate::params::{ExperimentSpec, ParamError, check_runs, defaults};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::{Spanned, Value};

/// A mistake in a sweep file, located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct PlanError {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
}

impl fmt::Display for PlanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            // About the file as a whole (it cannot be read): the message names it.
            return f.write_str(&self.message);
        }
        write!(
            f,
            "{}:{}:{}: {}",
            self.file, self.line, self.column, self.message
        )
    }
}

/// One point of a sweep: an experiment, and the parameters that define it as written.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// 0-based, in expansion order.
    pub id: u32,
    pub spec: ExperimentSpec,
    /// `irl` only.
    pub trainer: Option<TrainerChoice>,
    /// `aff` and `irl` only.
    pub affordances: Option<AffordanceChoice>,
    /// `irl` only: who advises.
    pub advisor: Option<Advisor>,
    /// Keys of `[params]` and `[grid]` that apply to this point (the others were left out).
    pub applied_shared: Vec<&'static str>,
}

/// Who answers an `irl` point's questions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Advisor {
    /// The frozen trainer, inside the workers.
    Builtin,
    /// Advisors attached to the sweep; a question waits at most `timeout_ms`.
    External { timeout_ms: u64 },
}

/// How long an external advisor has to answer, unless the file says.
pub const DEFAULT_ADVICE_TIMEOUT_MS: u64 = 1000;

/// A checked, expanded sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPlan {
    pub name: String,
    pub description: Option<String>,
    /// Runs of every point.
    pub runs: u64,
    /// The seed of every point.
    pub seed: u64,
    /// Runs per job, if the file says.
    pub job_runs: Option<u64>,
    pub points: Vec<Point>,
}

/// Keys of a point that are not experiment parameters: its inputs and who advises.
pub const INPUT_KEYS: [&str; 4] = ["trainer", "affordances", "advisor", "advice_timeout_ms"];

/// Every key a sweep file may set per point: the experiment parameters given per point
/// (`params::PARAMS`), then the inputs.
pub fn point_keys() -> Vec<&'static str> {
    crate::params::PARAMS
        .iter()
        .filter(|p| p.per_point)
        .map(|p| p.name)
        .chain(INPUT_KEYS)
        .collect()
}

type Table = BTreeMap<Spanned<String>, Spanned<Value>>;
type Grid = BTreeMap<Spanned<String>, Spanned<Vec<Spanned<Value>>>>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    name: Spanned<String>,
    description: Option<String>,
    runs: Option<Spanned<i64>>,
    episodes: Option<Spanned<i64>>,
    seed: Option<Spanned<i64>>,
    job_runs: Option<Spanned<i64>>,
    #[serde(default)]
    params: Table,
    #[serde(default)]
    grid: Grid,
    #[serde(default)]
    points: Vec<Spanned<Table>>,
}

/// Turns byte offsets of one file into line and column numbers.
struct Locator<'a> {
    file: String,
    text: &'a str,
}

impl Locator<'_> {
    fn error(&self, span: Range<usize>, message: impl Into<String>) -> PlanError {
        let start = span.start.min(self.text.len());
        let before = &self.text[..start];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        PlanError {
            file: self.file.clone(),
            line,
            column,
            message: message.into(),
        }
    }
}

/// Reads and plans a sweep file. Relative trainer paths are relative to the file's directory.
pub fn load(path: &Path) -> Result<SweepPlan, PlanError> {
    load_with_text(path).map(|(plan, _)| plan)
}

/// The directory a sweep file's relative paths are relative to.
pub fn base_dir(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

/// `load`, and the file's bytes (a sharded sweep pins them).
pub fn load_with_text(path: &Path) -> Result<(SweepPlan, Vec<u8>), PlanError> {
    let unreadable = |message: String| PlanError {
        file: path.display().to_string(),
        line: 0,
        column: 0,
        message,
    };
    let bytes =
        crate::limits::read_input(path, "a sweep file", crate::limits::MAX_SWEEP_FILE_BYTES)
            .map_err(|e| unreadable(e.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        unreadable(format!(
            "{} is not UTF-8 text, as a sweep file is: {e}",
            path.display()
        ))
    })?;
    let plan = parse(&text, &path.display().to_string(), base_dir(path))?;
    Ok((plan, text.into_bytes()))
}

/// Plans a sweep from its text; `file` names it in messages.
pub fn parse(text: &str, file: &str, base_dir: &Path) -> Result<SweepPlan, PlanError> {
    let loc = Locator {
        file: file.into(),
        text,
    };
    let raw: RawSweep = toml::from_str(text).map_err(|e| {
        let span = e.span().unwrap_or(0..0);
        loc.error(span, e.message().trim().to_string())
    })?;

    if raw.name.get_ref().trim().is_empty() {
        return Err(loc.error(raw.name.span(), "name must not be empty"));
    }
    if raw.name.get_ref().chars().any(char::is_control) {
        return Err(loc.error(
            raw.name.span(),
            format!(
                "name = {:?}: must not hold control characters (it is printed and written to manifests)",
                raw.name.get_ref()
            ),
        ));
    }
    let runs = top_integer(&loc, raw.runs.as_ref(), "runs", defaults::RUNS, 1)?;
    check_runs(runs).map_err(|e| loc.error(raw.runs.as_ref().unwrap().span(), e.to_string()))?;
    let episodes = top_integer(
        &loc,
        raw.episodes.as_ref(),
        "episodes",
        defaults::EPISODES as u64,
        1,
    )?;
    let episodes = u32::try_from(episodes).map_err(|_| {
        loc.error(
            raw.episodes.as_ref().unwrap().span(),
            format!("episodes = {episodes}: at most {}", u32::MAX),
        )
    })?;
    let seed = top_integer(&loc, raw.seed.as_ref(), "seed", defaults::SEED, 0)?;
    let job_runs = match &raw.job_runs {
        Some(v) => Some(top_integer(&loc, Some(v), "job_runs", 0, 1)?),
        None => None,
    };

    let base = Draft {
        spec: ExperimentSpec {
            episodes,
            seed,
            ..ExperimentSpec::default()
        },
        ..Draft::default()
    };
    let mut base_draft = base.clone();
    for (key, value) in &raw.params {
        base_draft.set(&loc, key, value, base_dir, true)?;
    }

    let mut grid: Vec<_> = raw.grid.iter().collect();
    grid.sort_by_key(|(k, _)| k.span().start);
    for (key, values) in &grid {
        if let Some(given) = raw.params.keys().find(|k| k.get_ref() == key.get_ref()) {
            return Err(loc.error(
                key.span(),
                format!(
                    "{} is both in [params] (line {}) and in [grid]; keep one",
                    key.get_ref(),
                    loc.error(given.span(), "").line
                ),
            ));
        }
        if values.get_ref().is_empty() {
            return Err(loc.error(
                values.span(),
                format!("grid {} is an empty list", key.get_ref()),
            ));
        }
    }

    // Bounded before it is expanded: a grid's product can be astronomically large.
    let grid_points = grid
        .iter()
        .map(|(_, values)| values.get_ref().len() as u128)
        .try_fold(1u128, |n, len| n.checked_mul(len))
        .unwrap_or(u128::MAX);
    let listed = grid_points * !grid.is_empty() as u128 + raw.points.len() as u128;
    crate::limits::check_points(listed).map_err(|message| {
        let span = grid
            .first()
            .map_or_else(|| raw.points[0].span(), |(k, _)| k.span());
        loc.error(span, message)
    })?;
    let mut drafts = Vec::new();
    if !grid.is_empty() {
        let mut index = vec![0usize; grid.len()];
        'product: loop {
            let mut draft = base_draft.clone();
            for (g, (key, values)) in grid.iter().enumerate() {
                draft.set(&loc, key, &values.get_ref()[index[g]], base_dir, true)?;
            }
            drafts.push(draft);
            // Advance the last key fastest.
            for g in (0..grid.len()).rev() {
                index[g] += 1;
                if index[g] < grid[g].1.get_ref().len() {
                    continue 'product;
                }
                index[g] = 0;
            }
            break;
        }
    }
    for point in &raw.points {
        let mut draft = base_draft.clone();
        draft.table_span = Some(point.span());
        for (key, value) in point.get_ref() {
            draft.set(&loc, key, value, base_dir, false)?;
        }
        drafts.push(draft);
    }
    if drafts.is_empty() {
        drafts.push(base_draft.clone());
    }

    let mut points = Vec::with_capacity(drafts.len());
    // Keys of [params] and [grid] that applied to some point, and why the others did not.
    let mut used: BTreeMap<&'static str, bool> = BTreeMap::new();
    let mut unused_because: BTreeMap<&'static str, String> = BTreeMap::new();
    for (id, draft) in drafts.into_iter().enumerate() {
        let (point, dropped) = draft.finish(&loc, id as u32, text.len())?;
        for (key, why) in dropped {
            used.entry(key).or_insert(false);
            unused_because.entry(key).or_insert(why);
        }
        for key in point.applied_shared.iter() {
            used.insert(key, true);
        }
        points.push(point);
    }
    // A shared parameter that no point uses is a mistake, not a parameter for some points.
    for (key, applied) in &used {
        if !applied {
            let span = raw
                .params
                .keys()
                .chain(raw.grid.keys())
                .find(|k| k.get_ref() == key)
                .map(|k| k.span())
                .unwrap_or(0..0);
            return Err(loc.error(
                span,
                format!(
                    "{key} applies to no point of this sweep: {}",
                    unused_because[key]
                ),
            ));
        }
    }
    Ok(SweepPlan {
        name: raw.name.into_inner(),
        description: raw.description,
        runs,
        seed,
        job_runs,
        points,
    })
}

/// One experiment from parameters given as (key, value) pairs — a sweep file's `[params]` table
/// in another form (the Python package's keywords) — checked exactly as a sweep point is, with
/// the same messages (without a location: the key names the value). Relative paths are relative
/// to `base_dir`. `seed` is the experiment's; `episodes` is one of the keys.
pub fn experiment(params: &[(String, Value)], seed: u64, base_dir: &Path) -> Result<Point, String> {
    let loc = Locator {
        file: String::new(),
        text: "",
    };
    let mut draft = Draft {
        spec: ExperimentSpec {
            seed,
            ..ExperimentSpec::default()
        },
        ..Draft::default()
    };
    for (key, value) in params {
        let key = Spanned::new(0..0, key.clone());
        draft
            .set(
                &loc,
                &key,
                &Spanned::new(0..0, value.clone()),
                base_dir,
                false,
            )
            .map_err(|e| e.message)?;
    }
    // Keys are the point's own: each must apply to it.
    let (point, _) = draft.finish(&loc, 0, 0).map_err(|e| {
        // Every message of a point starts with where it is; here there is one point.
        let message = e.message.strip_prefix("point 0: ").unwrap_or(&e.message);
        message.to_string()
    })?;
    Ok(point)
}

/// A sweep table to be read from elsewhere than the directory its paths are relative to (the
/// Python package writes a plan given as a dict to a temporary file): its `trainer` and
/// `affordances` paths made absolute against `base_dir`, as `parse` would resolve them.
pub fn absolute_paths(sweep: &mut toml::Table, base_dir: &Path) {
    let fix = |key: &str, value: &mut Value| match (key, value) {
        ("trainer", Value::String(s)) if s != "default" => {
            *s = base_dir.join(&*s).display().to_string()
        }
        ("affordances", Value::String(s)) => *s = AffordanceChoice::parse(s, base_dir).describe(),
        _ => {}
    };
    let fix_table = |table: &mut toml::Table| {
        for (key, value) in table.iter_mut() {
            match value {
                Value::Array(items) => items.iter_mut().for_each(|v| fix(key, v)),
                value => fix(key, value),
            }
        }
    };
    for section in ["params", "grid"] {
        if let Some(Value::Table(table)) = sweep.get_mut(section) {
            fix_table(table);
        }
    }
    if let Some(Value::Array(points)) = sweep.get_mut("points") {
        for point in points {
            if let Value::Table(table) = point {
                fix_table(table);
            }
        }
    }
}

fn top_integer(
    loc: &Locator,
    value: Option<&Spanned<i64>>,
    name: &str,
    default: u64,
    min: i64,
) -> Result<u64, PlanError> {
    match value {
        None => Ok(default),
        Some(v) if *v.get_ref() >= min => Ok(*v.get_ref() as u64),
        Some(v) => Err(loc.error(
            v.span(),
            format!("{name} = {}: must be at least {min}", v.get_ref()),
        )),
    }
}

/// A point being assembled, with where each value came from.
#[derive(Debug, Clone, Default)]
struct Draft {
    spec: ExperimentSpec,
    trainer: Option<(TrainerChoice, Range<usize>)>,
    affordances: Option<(AffordanceChoice, Range<usize>)>,
    /// `advisor = "external"`.
    external: Option<bool>,
    advice_timeout_ms: Option<u64>,
    spans: BTreeMap<&'static str, Range<usize>>,
    table_span: Option<Range<usize>>,
    /// Keys set in [params] or [grid], shared by many points: a point they do not apply to
    /// leaves them out. Keys of the point's own table must apply.
    shared: Vec<&'static str>,
}

/// A shared key a point left out, and why it does not apply there.
type Dropped = (&'static str, String);

/// Why a key does not apply to a point; `None` if it does.
fn does_not_apply(key: &str, spec: &ExperimentSpec, external: bool) -> Option<String> {
    let irl = spec.method == Method::Irl;
    match key {
        "trainer" if !irl => Some(format!(
            "trainer applies only to method irl (this point is {})",
            spec.method
        )),
        "trainer" if external => Some(format!(
            "{key} belongs to the built-in advisor; an external advisor has its own"
        )),
        _ if external && crate::advice::TEACHER_PARAMS.contains(&key) => Some(format!(
            "{key} belongs to the built-in advisor; an external advisor has its own"
        )),
        "affordances" if spec.method == Method::Rl => {
            Some("affordances apply only to methods aff and irl (this point is rl)".to_string())
        }
        "advisor" | "advice_timeout_ms" if !irl => {
            Some(format!("{key} applies only to method irl"))
        }
        "advice_timeout_ms" if !external => {
            Some("advice_timeout_ms applies only to advisor = \"external\"".to_string())
        }
        _ if crate::params::param(key).is_some() => {
            spec.applies(key).err().map(|why| format!("{key} {why}"))
        }
        _ => None,
    }
}

impl Draft {
    fn set(
        &mut self,
        loc: &Locator,
        key: &Spanned<String>,
        value: &Spanned<Value>,
        base_dir: &Path,
        shared: bool,
    ) -> Result<(), PlanError> {
        let keys = point_keys();
        let Some(&name) = keys.iter().find(|k| **k == key.get_ref()) else {
            let err = crate::params::unknown_param(key.get_ref(), &keys);
            return Err(loc.error(key.span(), err.to_string()));
        };
        let span = value.span();
        let v = value.get_ref();
        let text = || -> Result<&str, PlanError> {
            v.as_str()
                .ok_or_else(|| loc.error(span.clone(), format!("{name} = {v}: expected a string")))
        };
        match name {
            "trainer" => {
                let s = text()?;
                let choice = if s == "default" {
                    TrainerChoice::Default
                } else {
                    TrainerChoice::File(base_dir.join(s))
                };
                self.trainer = Some((choice, span.clone()));
            }
            "affordances" => {
                let choice = AffordanceChoice::parse(text()?, base_dir);
                self.affordances = Some((choice, span.clone()));
            }
            "advisor" => {
                self.external = Some(match text()? {
                    "builtin" => false,
                    "external" => true,
                    other => {
                        return Err(loc.error(
                            span.clone(),
                            format!("advisor = \"{other}\": allowed: builtin, external"),
                        ));
                    }
                });
            }
            "advice_timeout_ms" => {
                self.advice_timeout_ms = Some(match v {
                    Value::Integer(i) if *i >= 1 && *i <= u32::MAX as i64 => *i as u64,
                    other => {
                        return Err(loc.error(
                            span.clone(),
                            format!(
                                "advice_timeout_ms = {other}: must be an integer between 1 and {}",
                                u32::MAX
                            ),
                        ));
                    }
                })
            }
            _ => self
                .spec
                .set(name, v)
                .map_err(|e| loc.error(span.clone(), e.to_string()))?,
        }
        self.spans.insert(name, span);
        self.shared.retain(|k| *k != name);
        if shared {
            self.shared.push(name);
        }
        Ok(())
    }

    /// The finished point, and the shared keys it left out with the reason.
    fn finish(
        mut self,
        loc: &Locator,
        id: u32,
        end: usize,
    ) -> Result<(Point, Vec<Dropped>), PlanError> {
        let external = self.external == Some(true) && self.spec.method == Method::Irl;
        let fallback = self.table_span.clone().unwrap_or(end..end);
        let at = |spans: &BTreeMap<&'static str, Range<usize>>, key: &str| {
            spans.get(key).cloned().unwrap_or(fallback.clone())
        };
        let mut dropped = Vec::new();
        let mut applied_shared = Vec::new();
        for key in std::mem::take(&mut self.shared) {
            match does_not_apply(key, &self.spec, external) {
                Some(why) => {
                    match key {
                        "trainer" => self.trainer = None,
                        "affordances" => self.affordances = None,
                        "advisor" => self.external = None,
                        "advice_timeout_ms" => self.advice_timeout_ms = None,
                        _ => self.spec.clear(key),
                    }
                    self.spans.remove(key);
                    dropped.push((key, why));
                }
                None => applied_shared.push(key),
            }
        }
        // What is left was written for this point (or applies to it): it must apply.
        for key in self.spans.keys() {
            if let Some(why) = does_not_apply(key, &self.spec, external) {
                return Err(loc.error(at(&self.spans, key), format!("point {id}: {why}")));
            }
        }
        self.spec.validate().map_err(|e: ParamError| {
            loc.error(at(&self.spans, e.name), format!("point {id}: {e}"))
        })?;
        let affordances = match self.spec.method {
            Method::Rl => None,
            _ => Some(
                self.affordances
                    .map_or(AffordanceChoice::Learned, |(choice, _)| choice),
            ),
        };
        let advisor = (self.spec.method == Method::Irl).then_some(if external {
            Advisor::External {
                timeout_ms: self.advice_timeout_ms.unwrap_or(DEFAULT_ADVICE_TIMEOUT_MS),
            }
        } else {
            Advisor::Builtin
        });
        let trainer = (self.spec.method == Method::Irl && !external).then(|| {
            self.trainer
                .map_or(TrainerChoice::Default, |(choice, _)| choice)
        });
        Ok((
            Point {
                id,
                spec: self.spec,
                trainer,
                affordances,
                advisor,
                applied_shared,
            },
            dropped,
        ))
    }
}

impl SweepPlan {
    /// The resolved plan as TOML, for `sweep.toml`: every point with every parameter.
    pub fn resolved_toml(&self) -> String {
        let mut out = format!("name = {}\n", Value::from(self.name.clone()));
        if let Some(d) = &self.description {
            out.push_str(&format!("description = {}\n", Value::from(d.clone())));
        }
        out.push_str(&format!("runs = {}\nseed = {}\n", self.runs, self.seed));
        for point in &self.points {
            out.push_str(&format!("\n[[points]]\nid = {}\n", point.id));
            for (key, value) in point.columns() {
                if !value.is_empty() {
                    let quoted = match crate::params::param(key) {
                        Some(p) => matches!(p.kind, crate::params::Kind::Choice(_)),
                        None => matches!(key, "trainer" | "affordances" | "advisor"),
                    };
                    let value = if quoted {
                        Value::from(value).to_string()
                    } else {
                        value
                    };
                    out.push_str(&format!("{key} = {value}\n"));
                }
            }
        }
        out
    }

    /// A 64-bit identity of everything that decides the results (not job sizes or workers):
    /// the resolved plan and `inputs`, the checksums of the files and models it resolved to.
    pub fn hash(&self, inputs: &str) -> u64 {
        let text = format!("{}\n{inputs}", self.resolved_toml());
        crate::fileformat::fnv1a(text.as_bytes())
    }
}

impl Point {
    /// The level of the point's `episode_to_threshold` (`summary.csv`).
    pub fn threshold_steps(&self) -> f64 {
        (self.spec.threshold_steps).unwrap_or(crate::params::defaults::THRESHOLD_STEPS)
    }

    /// The point's parameters as (column, value) for `points.csv`: every experiment parameter
    /// given per point, then the inputs; empty where not applicable.
    pub fn columns(&self) -> Vec<(&'static str, String)> {
        let entries = self.spec.entries();
        let mut out: Vec<(&'static str, String)> = crate::params::PARAMS
            .iter()
            .filter(|p| p.per_point)
            .map(|p| {
                let value = entries.iter().find(|(name, _)| *name == p.name);
                let text = match value {
                    Some((_, Value::String(s))) => s.clone(),
                    Some((_, v)) => v.to_string(),
                    None => String::new(),
                };
                (p.name, text)
            })
            .collect();
        let external = matches!(self.advisor, Some(Advisor::External { .. }));
        if external {
            // An external advisor's consistency (and threshold, bad advice) is its own, not
            // the point's.
            for (name, text) in out.iter_mut() {
                if crate::advice::TEACHER_PARAMS.contains(name) {
                    text.clear();
                }
            }
        }
        out.extend([
            (
                "trainer",
                match &self.trainer {
                    Some(TrainerChoice::Default) => "default".into(),
                    Some(TrainerChoice::File(p)) => p.display().to_string(),
                    None => String::new(),
                },
            ),
            (
                "affordances",
                self.affordances
                    .as_ref()
                    .map(AffordanceChoice::describe)
                    .unwrap_or_default(),
            ),
            (
                "advisor",
                match self.advisor {
                    Some(Advisor::Builtin) => "builtin".into(),
                    Some(Advisor::External { .. }) => "external".into(),
                    None => String::new(),
                },
            ),
            (
                "advice_timeout_ms",
                match self.advisor {
                    Some(Advisor::External { timeout_ms }) => timeout_ms.to_string(),
                    _ => String::new(),
                },
            ),
        ]);
        out
    }
}

/// Example sweep files shipped in `scripts/sweeps/`, for tests and users.
pub fn example_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/sweeps")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<SweepPlan, PlanError> {
        parse(text, "s.toml", Path::new("/base"))
    }

    #[test]
    fn the_issue_example_expands_to_five_points() {
        let p = plan(
            "name = \"consistency\"\nruns = 100\nepisodes = 100\nseed = 1\n[params]\nmethod = \"irl\"\nfeedback = 0.5\n[grid]\nconsistency = [0.1, 0.3, 0.5, 0.7, 0.9]\n",
        )
        .unwrap();
        assert_eq!(p.points.len(), 5);
        assert_eq!(p.points[2].spec.consistency, Some(0.5));
        assert_eq!(p.points[2].spec.feedback, Some(0.5));
        assert_eq!(p.points[2].spec.episodes, 100);
        assert_eq!(p.points[2].trainer, Some(TrainerChoice::Default));
        assert_eq!(p.points[2].affordances, Some(AffordanceChoice::Learned));
    }

    #[test]
    fn grid_is_a_product_with_the_first_key_slowest_then_explicit_points() {
        let p = plan(
            "name = \"g\"\n[params]\nmethod = \"irl\"\n[grid]\nfeedback = [0.1, 0.9]\nconsistency = [0.2, 0.4, 0.6]\n[[points]]\nmethod = \"aff\"\n[[points]]\nmethod = \"irl\"\ntrainer = \"t.bin\"\n",
        )
        .unwrap();
        let lc: Vec<_> = p.points[..6]
            .iter()
            .map(|q| (q.spec.feedback.unwrap(), q.spec.consistency.unwrap()))
            .collect();
        assert_eq!(
            lc,
            [
                (0.1, 0.2),
                (0.1, 0.4),
                (0.1, 0.6),
                (0.9, 0.2),
                (0.9, 0.4),
                (0.9, 0.6)
            ]
        );
        assert_eq!(p.points[6].spec.method, Method::Aff);
        assert_eq!(
            p.points[7].trainer,
            Some(TrainerChoice::File("/base/t.bin".into()))
        );
        assert_eq!(p.points.len(), 8);
    }

    fn err(text: &str) -> PlanError {
        plan(text).unwrap_err()
    }

    #[test]
    fn mistakes_are_located() {
        let e = err("name = \"x\"\nrunz = 5\n");
        assert_eq!((e.line, e.column), (2, 1), "{e}");
        assert!(e.message.contains("runz"), "{e}");

        let e = err("name = \"x\"\n[params]\nconsistancy = 0.5\n");
        assert_eq!((e.line, e.column), (3, 1), "{e}");
        assert!(e.message.contains("did you mean consistency"), "{e}");

        let e = err("name = \"x\"\n[params]\nmethod = \"irl\"\n[grid]\nfeedback = [0.5, 1.5]\n");
        assert_eq!((e.line, e.column), (5, 18), "{e}");
        assert!(e.message.contains("feedback = 1.5"), "{e}");
        assert!(e.message.contains("point 1"), "{e}");

        let e = err("name = \"x\"\n[params]\nalpha = \"fast\"\n");
        assert_eq!(e.line, 3, "{e}");
        assert!(e.message.contains("expected a number"), "{e}");

        let e = err("name = \"x\"\nruns = 0\n");
        assert_eq!((e.line, e.column), (2, 8), "{e}");

        let e = err("name = \"x\"\n[params]\nmethod = \"aff\"\nfeedback = 0.5\n");
        assert_eq!(e.line, 4, "{e}");
        assert!(e.message.contains("only to method irl"), "{e}");

        let e = err(
            "name = \"x\"\n[params]\nmethod = \"irl\"\n[[points]]\nmethod = \"aff\"\ndecay = 0.9\n",
        );
        assert_eq!(e.line, 6, "{e}");

        let e = err("name = \"x\"\n[params]\nmethod = \"aff\"\ntrainer = \"t.bin\"\n");
        assert_eq!(e.line, 4, "{e}");

        let e = err("name = \"x\"\n[params]\nmethod = \"rl\"\naffordances = \"oracle\"\n");
        assert_eq!(e.line, 4, "{e}");

        let e = err(
            "name = \"x\"\n[params]\nmethod = \"irl\"\nadvisor = \"external\"\nconsistency = 0.5\n",
        );
        assert_eq!(e.line, 5, "{e}");
        let e = err("name = \"x\"\n[params]\nmethod = \"irl\"\nadvice_timeout_ms = 5\n");
        assert_eq!(e.line, 4, "{e}");
        let p = plan("name = \"x\"\n[params]\nmethod = \"irl\"\nadvisor = \"external\"\nadvice_timeout_ms = 50\n").unwrap();
        assert_eq!(
            p.points[0].advisor,
            Some(Advisor::External { timeout_ms: 50 })
        );
        assert_eq!(p.points[0].trainer, None);

        let e = err("name = \"x\"\n[grid]\nalpha = 0.3\n");
        assert_eq!(e.line, 3, "{e}");

        let e = err("name = \"x\"\n[params]\nalpha = 0.3\n[grid]\nalpha = [0.1]\n");
        assert!(e.message.contains("both in [params]"), "{e}");

        let e = err("name = \"x\"\n[grid]\nalpha = []\n");
        assert!(e.message.contains("empty"), "{e}");

        let e = err("name = \"x\"\n[params]\nmethod = \"sarsa\"\n");
        assert!(e.message.contains("rl, aff, irl"), "{e}");

        let e = err("name = \"x\"\nepisodes = 1.5\n");
        assert_eq!(e.line, 2, "{e}");

        let e = err("runs = 3\n");
        assert!(e.message.contains("name"), "{e}");
    }

    #[test]
    fn key_value_pairs_are_checked_as_a_sweep_point_is() {
        let pairs = |kv: &[(&str, Value)]| -> Vec<(String, Value)> {
            kv.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
        };
        let base = Path::new("/base");
        let p = experiment(
            &pairs(&[("method", "irl".into()), ("feedback", 0.3.into())]),
            7,
            base,
        )
        .unwrap();
        assert_eq!((p.spec.seed, p.spec.feedback), (7, Some(0.3)));
        assert_eq!(p.trainer, Some(TrainerChoice::Default));
        let e = experiment(&pairs(&[("alpah", 0.1.into())]), 1, base).unwrap_err();
        assert!(
            e.starts_with("unknown parameter alpah; did you mean alpha?"),
            "{e}"
        );
        let e = experiment(&pairs(&[("alpha", 2.into())]), 1, base).unwrap_err();
        assert_eq!(e, "alpha = 2: the learning rate α must be in (0, 1]");
        let e = experiment(
            &pairs(&[("method", "rl".into()), ("decay", 0.5.into())]),
            1,
            base,
        )
        .unwrap_err();
        assert!(e.contains("only to method irl"), "{e}");
    }

    #[test]
    fn a_point_of_another_method_does_not_inherit_irl_parameters() {
        let p = plan(
            "name = \"x\"\n[params]\nmethod = \"irl\"\nconsistency = 0.5\ntrainer = \"t.bin\"\n[[points]]\n[[points]]\nmethod = \"aff\"\n",
        )
        .unwrap();
        assert_eq!(p.points[0].spec.consistency, Some(0.5));
        assert_eq!(p.points[1].spec.consistency, None);
        assert_eq!(p.points[1].trainer, None);
    }

    #[test]
    fn the_json_schema_lists_every_point_key() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas/sweep.schema.json");
        let schema: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let keys = |v: &serde_json::Value| -> std::collections::BTreeSet<String> {
            v.as_object().unwrap().keys().cloned().collect()
        };
        let expected: std::collections::BTreeSet<String> =
            point_keys().iter().map(|k| k.to_string()).collect();
        assert_eq!(keys(&schema["$defs"]["params"]["properties"]), expected);
        assert_eq!(keys(&schema["properties"]["grid"]["properties"]), expected);
    }

    #[test]
    fn a_shared_parameter_applies_where_it_can_and_must_apply_somewhere() {
        let p = plan(
            "name = \"x\"\n[params]\nfeedback = 0.3\nreading = \"authors\"\n[grid]\nmethod = [\"aff\", \"irl\"]\n",
        )
        .unwrap();
        assert_eq!(p.points[0].spec.feedback, None);
        assert_eq!(p.points[1].spec.feedback, Some(0.3));
        assert!(
            p.points
                .iter()
                .all(|q| q.spec.reading == crate::params::Reading::Authors)
        );
        let toml = p.resolved_toml();
        assert!(toml.contains("reading = \"authors\""), "{toml}");
        assert!(toml.contains("failure_q = -0.1"), "{toml}");
        let e = err("name = \"x\"\n[params]\nmethod = \"aff\"\n[grid]\ndecay = [0.9, 1.0]\n");
        assert_eq!(e.line, 5, "{e}");
        assert!(e.message.contains("applies to no point"), "{e}");
    }

    #[test]
    fn the_plan_hash_follows_the_resolved_parameters_only() {
        let a = plan("name = \"x\"\n[params]\nmethod = \"aff\"\n").unwrap();
        let b =
            plan("name = \"x\"\njob_runs = 3\n[params]\nmethod = \"aff\"\nalpha = 0.3\n").unwrap();
        let c = plan("name = \"x\"\n[params]\nmethod = \"aff\"\nalpha = 0.4\n").unwrap();
        assert_eq!(a.hash(""), b.hash(""));
        assert_ne!(a.hash(""), c.hash(""));
        assert_ne!(
            a.hash("trainer t.bin 1234abcd"),
            a.hash("trainer t.bin 1234abce")
        );
    }
}
