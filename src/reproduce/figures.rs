//! The paper's Fig. 10–17 drawn from the sweeps' data as SVG (plotters' SVG backend: text is
//! emitted as `<text>` elements, so no font files are needed to draw, only to view).
//!
//! Every curve is the mean over runs per episode; its 95 % confidence band (`ci95_*`) is
//! shaded beneath the lines, light enough that six overlapping bands leave the lines readable.
//! Actions are drawn on a log axis: they span 15 to over 1000 within one figure, and on a
//! linear axis everything after the first few episodes would be squashed into the bottom
//! tenth, where the curves differ.

use super::data::ExperimentData;
use super::findings::{FIG12_EPISODES, SMOOTHING, moving_average};
use irlab_schemas::rows::EpisodeRow;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::ops::Range;

const SIZE: (u32, u32) = (1000, 640);
const HEADER: u32 = 64;
const FONT: &str = "sans-serif";

/// The reference curve (aff) is black in every figure; rl is vermilion; the five parameter
/// values go from blue (0.1) to red (0.9), so the order reads off the colours.
const REFERENCE: RGBColor = RGBColor(0, 0, 0);
const RL: RGBColor = RGBColor(213, 94, 0);
const LEVEL_COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(23, 190, 207),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
];
const GUIDE: RGBColor = RGBColor(120, 120, 120);
/// Where reward figures cut their axis (see `Figure::y_floor`).
const REWARD_FLOOR: f64 = -2.0;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mark {
    Line {
        width: u32,
    },
    /// A thin, pale line under a thick one of the same colour (noisy per-episode means).
    Faint,
    Dashed,
    Crosses,
    /// A line with a dot at every point (values at a few positions, e.g. budgets).
    LineDots,
}

#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text; tests find the series by it.
    pub label: String,
    pub color: RGBColor,
    pub mark: Mark,
    pub points: Vec<(f64, f64)>,
    /// (episode, low, high) of the 95 % confidence band; empty for none.
    pub band: Vec<(f64, f64, f64)>,
}

/// A second y axis on the right (Fig. 10's success rate).
#[derive(Debug, Clone)]
pub struct Secondary {
    pub label: String,
    pub range: Range<f64>,
    pub series: Vec<Series>,
}

/// The horizontal axis of a figure.
#[derive(Debug, Clone)]
pub struct XAxis {
    pub label: String,
    pub range: Range<f64>,
    /// Names for the ticks at these positions (a categorical axis); empty: numbers.
    pub names: Vec<(f64, String)>,
}

impl XAxis {
    /// Episodes 0 to `episodes`.
    pub fn episodes(episodes: u32) -> XAxis {
        XAxis {
            label: "episode".into(),
            range: 0.0..episodes as f64,
            names: Vec::new(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Figure {
    /// `fig10` … `fig17`: the file name.
    pub id: &'static str,
    pub caption: String,
    /// A line under the caption: what is averaged, what the shading is.
    pub subtitle: String,
    pub y_label: String,
    /// The x axis: episodes 0..E for the paper's figures.
    pub x: XAxis,
    pub log_y: bool,
    /// The lowest y shown: reward figures cut their first episodes off (a reward of −10 in
    /// episode 1 would squash the range near 0.8 where the curves differ); the subtitle says so.
    pub y_floor: Option<f64>,
    pub series: Vec<Series>,
    pub secondary: Option<Secondary>,
    pub legend: SeriesLabelPosition,
}

fn mean_of(rows: &[EpisodeRow], f: impl Fn(&EpisodeRow) -> f64) -> Vec<(f64, f64)> {
    rows.iter().map(|r| (r.episode as f64, f(r))).collect()
}

fn band_of(
    rows: &[EpisodeRow],
    mean: impl Fn(&EpisodeRow) -> f64,
    half: impl Fn(&EpisodeRow) -> Option<f64>,
) -> Vec<(f64, f64, f64)> {
    rows.iter()
        .filter_map(|r| {
            let h = half(r)?;
            Some((r.episode as f64, mean(r) - h, mean(r) + h))
        })
        .collect()
}

/// A mean per episode as a line, with its 95 % confidence band.
fn mean_series(
    label: &str,
    color: RGBColor,
    rows: &[EpisodeRow],
    mean: fn(&EpisodeRow) -> f64,
    ci95: fn(&EpisodeRow) -> Option<f64>,
) -> Series {
    Series {
        label: label.into(),
        color,
        mark: Mark::Line { width: 2 },
        points: mean_of(rows, mean),
        band: band_of(rows, mean, ci95),
    }
}

fn actions_series(label: &str, color: RGBColor, rows: &[EpisodeRow]) -> Series {
    mean_series(label, color, rows, |r| r.mean_steps, |r| r.ci95_steps)
}

fn reward_series(label: &str, color: RGBColor, rows: &[EpisodeRow]) -> Series {
    mean_series(label, color, rows, |r| r.mean_reward, |r| r.ci95_reward)
}

fn level_line(label: &str, level: f64, episodes: u32) -> Series {
    Series {
        label: label.into(),
        color: GUIDE,
        mark: Mark::Dashed,
        points: vec![(1.0, level), (episodes as f64, level)],
        band: Vec::new(),
    }
}

/// The 50-episode moving average of a per-episode mean, as a line (the paper's smoothing).
pub fn moving_average_series(
    label: &str,
    color: RGBColor,
    rows: &[EpisodeRow],
    value: impl Fn(&EpisodeRow) -> f64,
) -> Series {
    let values: Vec<f64> = rows.iter().map(value).collect();
    Series {
        label: label.into(),
        color,
        mark: Mark::Line { width: 2 },
        points: moving_average(&values, SMOOTHING)
            .into_iter()
            .enumerate()
            .map(|(i, v)| ((i + 1) as f64, v))
            .collect(),
        band: Vec::new(),
    }
}

fn subtitle(runs: u64) -> String {
    format!("mean over {runs} runs per episode; shaded: 95 % confidence interval of the mean")
}

/// The colour of a curve of an irl experiment: black for the aff reference, else by level.
fn curve_color(data: &ExperimentData, index: usize) -> RGBColor {
    match data.experiment.curves[index].method {
        crate::engine::Method::Irl => LEVEL_COLORS[index % LEVEL_COLORS.len()],
        _ => REFERENCE,
    }
}

/// All eight figures from the loaded experiments.
pub fn paper_figures(data: &[ExperimentData]) -> Vec<Figure> {
    let by_name = |name: &str| {
        data.iter()
            .find(|d| d.experiment.name == name)
            .unwrap_or_else(|| panic!("no data for {name}"))
    };
    let base = by_name("baseline");
    let (_, rl) = base.curve("rl");
    let (_, aff) = base.curve("aff");
    let e = base.experiment.episodes;
    let smoothed_success = |rows: &[EpisodeRow]| {
        let rates: Vec<f64> = rows.iter().map(|r| 100.0 * r.success_rate).collect();
        moving_average(&rates, SMOOTHING)
            .into_iter()
            .enumerate()
            .map(|(i, v)| ((i + 1) as f64, v))
            .collect()
    };
    let mut figures = vec![Figure {
        id: "fig10",
        caption: "Fig. 10 — actions per episode and success rate: classic RL vs RL + affordances"
            .into(),
        subtitle: format!(
            "mean over {} runs (rl: over the runs that succeeded, only episodes with a success); shaded: 95 % CI",
            base.runs()
        ),
        y_label: "actions per episode (log scale)".into(),
        x: XAxis::episodes(e),
        log_y: true,
        y_floor: None,
        series: vec![
            actions_series("aff: actions", REFERENCE, aff),
            Series {
                label: "rl: actions of successful runs".into(),
                color: RL,
                mark: Mark::Crosses,
                points: rl
                    .iter()
                    .filter_map(|r| Some((r.episode as f64, r.mean_steps_success?)))
                    .collect(),
                band: Vec::new(),
            },
        ],
        secondary: Some(Secondary {
            label: format!("success rate, %  ({SMOOTHING}-episode moving average)"),
            range: 0.0..105.0,
            series: vec![
                Series {
                    label: "aff: success rate".into(),
                    color: REFERENCE,
                    mark: Mark::Dashed,
                    points: smoothed_success(aff),
                    band: Vec::new(),
                },
                Series {
                    label: "rl: success rate".into(),
                    color: RL,
                    mark: Mark::Dashed,
                    points: smoothed_success(rl),
                    band: Vec::new(),
                },
            ],
        }),
        legend: SeriesLabelPosition::MiddleRight,
    }];

    let rewards: Vec<f64> = rl.iter().map(|r| r.mean_reward).collect();
    figures.push(Figure {
        id: "fig11",
        caption: "Fig. 11 — collected reward per episode: classic RL".into(),
        subtitle: subtitle(base.runs()),
        y_label: "reward".into(),
        x: XAxis::episodes(e),
        log_y: false,
        y_floor: None,
        series: vec![
            Series {
                mark: Mark::Faint,
                ..reward_series("rl: reward per episode", RL, rl)
            },
            Series {
                label: format!("rl: {SMOOTHING}-episode moving average"),
                color: RL,
                mark: Mark::Line { width: 3 },
                points: moving_average(&rewards, SMOOTHING)
                    .into_iter()
                    .enumerate()
                    .map(|(i, v)| ((i + 1) as f64, v))
                    .collect(),
                band: Vec::new(),
            },
        ],
        secondary: None,
        legend: SeriesLabelPosition::LowerLeft,
    });

    let first = FIG12_EPISODES.min(e) as usize;
    figures.push(Figure {
        id: "fig12",
        caption: format!(
            "Fig. 12 — collected reward per episode: RL + affordances, first {first} episodes"
        ),
        subtitle: subtitle(base.runs()),
        y_label: "reward".into(),
        x: XAxis::episodes(first as u32),
        log_y: false,
        y_floor: Some(REWARD_FLOOR),
        series: vec![
            reward_series("aff: reward", REFERENCE, &aff[..first]),
            level_line("reward 0.8", 0.8, first as u32),
        ],
        secondary: None,
        legend: SeriesLabelPosition::LowerRight,
    });

    for (name, actions_id, reward_id, what) in [
        (
            "feedback",
            "fig13",
            Some("fig14"),
            "by probability of feedback L (C = 1)",
        ),
        (
            "consistency",
            "fig15",
            Some("fig16"),
            "by consistency C (L = 0.5)",
        ),
        (
            "decay",
            "fig17",
            None,
            "with decaying feedback L0 · 0.95^episode (C = 1)",
        ),
    ] {
        let d = by_name(name);
        let number = |id: &str| id.trim_start_matches("fig").to_string();
        let curves = |series: fn(&str, RGBColor, &[EpisodeRow]) -> Series| {
            d.experiment
                .curves
                .iter()
                .enumerate()
                .map(|(i, c)| series(&c.label, curve_color(d, i), &d.rows[i]))
                .collect::<Vec<_>>()
        };
        figures.push(Figure {
            id: actions_id,
            caption: format!(
                "Fig. {} — actions per episode, interactive RL {what}",
                number(actions_id)
            ),
            subtitle: subtitle(d.runs()),
            y_label: "actions per episode (log scale)".into(),
            x: XAxis::episodes(d.experiment.episodes),
            log_y: true,
            y_floor: None,
            series: curves(actions_series),
            secondary: None,
            legend: SeriesLabelPosition::UpperRight,
        });
        if let Some(reward_id) = reward_id {
            let mut series = curves(reward_series);
            series.push(level_line("reward 0.8", 0.8, d.experiment.episodes));
            figures.push(Figure {
                id: reward_id,
                caption: format!(
                    "Fig. {} — collected reward per episode, interactive RL {what}",
                    number(reward_id)
                ),
                subtitle: subtitle(d.runs()),
                y_label: "reward".into(),
                x: XAxis::episodes(d.experiment.episodes),
                log_y: false,
                y_floor: Some(REWARD_FLOOR),
                series,
                secondary: None,
                legend: SeriesLabelPosition::LowerRight,
            });
        }
    }
    figures
}

/// The y range that shows every point and band, with a margin; log ranges start and end on
/// round numbers, so the axis has labelled ticks at both ends.
fn y_range(series: &[Series], log: bool, floor: Option<f64>) -> Range<f64> {
    let (lo, hi) = value_bounds(series, log).unwrap_or(if log { (1.0, 10.0) } else { (0.0, 1.0) });
    if log {
        // Never below 1 action: a band's low edge near 0 would stretch the axis over decades
        // where no curve is.
        let lo = 10f64.powf(lo.max(1.0).log10().floor());
        let decade = 10f64.powf(hi.log10().floor());
        let hi = [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * decade)
            .find(|&v| v >= hi * 1.05)
            .unwrap_or(10.0 * decade);
        lo..hi
    } else {
        let lo = floor.map_or(lo, |f| lo.max(f));
        let pad = ((hi - lo) * 0.05).max(0.05);
        (lo - pad)..(hi + pad)
    }
}

/// Ticks of a log axis: labelled (1, 2, 5 × 10^k) and light (the other integers × 10^k).
fn log_ticks(range: &Range<f64>) -> (Vec<f64>, Vec<f64>) {
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    let mut decade = 10f64.powf(range.start.log10().floor());
    while decade <= range.end {
        for m in 1..10 {
            let v = m as f64 * decade;
            if v < range.start * 0.999 || v > range.end * 1.001 {
                continue;
            }
            if [1, 2, 5].contains(&m) {
                bold.push(v);
            } else {
                light.push(v);
            }
        }
        decade *= 10.0;
    }
    (bold, light)
}

/// The lowest and highest value of the points and bands (positive ones only on a log axis).
fn value_bounds(series: &[Series], log: bool) -> Option<(f64, f64)> {
    let values = series.iter().flat_map(|s| {
        s.points
            .iter()
            .map(|p| p.1)
            .chain(s.band.iter().flat_map(|b| [b.1, b.2]))
    });
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    lo.is_finite().then_some((lo, hi))
}

impl Figure {
    /// The figure as an SVG document.
    pub fn to_svg(&self) -> anyhow::Result<String> {
        let range = y_range(&self.series, self.log_y, self.y_floor);
        if self.log_y {
            // Labelled ticks at 1, 2, 5 × 10^k and light lines at the other integers × 10^k:
            // plotters' own log ticks label only the powers of ten on short ranges.
            let (bold, light) = log_ticks(&range);
            self.render(
                range
                    .log_scale()
                    .with_key_points(bold)
                    .with_light_points(light),
            )
        } else {
            self.render(range)
        }
    }

    fn render<Y>(&self, y: Y) -> anyhow::Result<String>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
            root.fill(&WHITE).map_err(draw_error)?;
            let (header, body) = root.split_vertically(HEADER);
            self.draw_header(&header)?;
            self.draw_body(&body, y)?;
            root.present().map_err(draw_error)?;
        }
        Ok(svg)
    }

    fn draw_header(&self, area: &DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()> {
        let center = (SIZE.0 / 2) as i32;
        let centered = |size: u32| {
            TextStyle::from((FONT, size).into_font())
                .pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Top,
                ))
                .color(&BLACK)
        };
        area.draw(&Text::new(self.caption.clone(), (center, 10), centered(22)))
            .map_err(draw_error)?;
        let mut subtitle = self.subtitle.clone();
        let means: Vec<Series> = self
            .series
            .iter()
            .map(|s| Series {
                band: Vec::new(),
                ..s.clone()
            })
            .collect();
        if let (Some(floor), Some((lo, _))) = (self.y_floor, value_bounds(&means, false))
            && lo < floor
        {
            subtitle.push_str(&format!(
                "; axis cut at {floor} (lowest mean {})",
                axis_number(lo)
            ));
        }
        area.draw(&Text::new(
            subtitle,
            (center, 40),
            centered(15).color(&GUIDE),
        ))
        .map_err(draw_error)?;
        Ok(())
    }

    fn draw_body<Y>(&self, area: &DrawingArea<SVGBackend, Shift>, y: Y) -> anyhow::Result<()>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let x = self.x.range.clone();
        let names = self.x.names.clone();
        let x_labels = move |v: &f64| {
            if names.is_empty() {
                axis_number(*v)
            } else {
                names
                    .iter()
                    .find(|(at, _)| (at - v).abs() < 1e-9)
                    .map_or(String::new(), |(_, n)| n.clone())
            }
        };
        let secondary_range = self
            .secondary
            .as_ref()
            .map_or(0.0..1.0, |s| s.range.clone());
        let mut builder = ChartBuilder::on(area);
        builder
            .margin_left(12)
            .margin_right(if self.secondary.is_some() { 12 } else { 28 })
            .margin_bottom(12)
            .x_label_area_size(50)
            .y_label_area_size(80);
        if self.secondary.is_some() {
            builder.right_y_label_area_size(80);
        }
        let mut chart = builder
            .build_cartesian_2d(x.clone(), y)
            .map_err(draw_error)?
            .set_secondary_coord(x, secondary_range);
        chart
            .configure_mesh()
            .x_desc(self.x.label.as_str())
            .y_desc(self.y_label.as_str())
            .axis_desc_style((FONT, 17))
            .label_style((FONT, 14))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .x_label_formatter(&x_labels)
            .y_label_formatter(&|v| axis_number(*v))
            .x_max_light_lines(if self.x.range.end > 200.0 || !self.x.names.is_empty() {
                1
            } else {
                4
            })
            .y_max_light_lines(4)
            .draw()
            .map_err(draw_error)?;
        if let Some(secondary) = &self.secondary {
            chart
                .configure_secondary_axes()
                .y_desc(secondary.label.as_str())
                .y_label_formatter(&|v| axis_number(*v))
                .axis_desc_style((FONT, 17))
                .label_style((FONT, 14))
                .draw()
                .map_err(draw_error)?;
        }
        let bottom = chart.y_range().start;
        let top = chart.y_range().end;
        let clamp = |v: f64| v.clamp(bottom, top);

        // Bands first, all of them, so no band covers another curve's line.
        for s in &self.series {
            if s.band.is_empty() {
                continue;
            }
            let outline: Vec<(f64, f64)> = s
                .band
                .iter()
                .map(|b| (b.0, clamp(b.1)))
                .chain(s.band.iter().rev().map(|b| (b.0, clamp(b.2))))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    s.color.mix(0.14).filled(),
                )))
                .map_err(draw_error)?;
        }
        for s in &self.series {
            // Points beyond a cut axis run along its edge rather than over the labels.
            let shown = Series {
                points: s.points.iter().map(|&(x, y)| (x, clamp(y))).collect(),
                band: Vec::new(),
                ..s.clone()
            };
            draw_series(&mut chart, &shown, false)?;
        }
        if let Some(secondary) = &self.secondary {
            for s in &secondary.series {
                draw_series(&mut chart, s, true)?;
            }
        }
        chart
            .configure_series_labels()
            .position(self.legend.clone())
            .margin(14)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.88))
            .border_style(RGBColor(170, 170, 170))
            .draw()
            .map_err(draw_error)?;
        Ok(())
    }
}

type Chart<'a, 'b, Y> = plotters::chart::DualCoordChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, Y>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_series<'a, Y>(
    chart: &mut Chart<'a, 'a, Y>,
    s: &Series,
    secondary: bool,
) -> anyhow::Result<()>
where
    Y: Ranged<ValueType = f64>,
{
    let color = s.color;
    let legend_line = move |width: u32| {
        move |(x, y): (i32, i32)| {
            PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(width))
        }
    };
    macro_rules! draw {
        ($series:expr) => {
            if secondary {
                chart.draw_secondary_series($series).map_err(draw_error)?
            } else {
                chart.draw_series($series).map_err(draw_error)?
            }
        };
    }
    match s.mark {
        Mark::Line { width } => {
            draw!(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(width)
            ))
            .label(s.label.as_str())
            .legend(legend_line(width));
        }
        Mark::Faint => {
            draw!(LineSeries::new(
                s.points.iter().copied(),
                color.mix(0.35).stroke_width(1)
            ))
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.mix(0.35).stroke_width(1))
            });
        }
        Mark::Dashed => {
            draw!(DashedLineSeries::new(
                s.points.iter().copied(),
                7,
                5,
                color.stroke_width(2)
            ))
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (9, 0)], color.stroke_width(2))
                    + PathElement::new(vec![(14, 0), (24, 0)], color.stroke_width(2))
            });
        }
        Mark::LineDots => {
            draw!(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2)
            ))
            .label(s.label.as_str())
            .legend(legend_line(2));
            draw!(s.points.iter().map(|&p| Circle::new(p, 4, color.filled())));
        }
        Mark::Crosses => {
            draw!(
                s.points
                    .iter()
                    .map(|&p| Cross::new(p, 3, color.stroke_width(1)))
            )
            .label(s.label.as_str())
            .legend(move |(x, y)| Cross::new((x + 12, y), 4, color.stroke_width(2)));
        }
    }
    Ok(())
}

/// Axis numbers without float noise: 0.8, not 0.8000000000000002; 200, not 200.0.
fn axis_number(v: f64) -> String {
    if v.abs() >= 10.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        let text = format!("{v:.2}");
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn draw_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> anyhow::Error {
    anyhow::anyhow!("drawing a figure: {e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_axes_have_labelled_ticks_at_one_two_five() {
        let (bold, light) = log_ticks(&(10.0..1000.0));
        assert_eq!(bold, [10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0]);
        assert_eq!(light.len(), 12);
        let range = y_range(
            &[Series {
                label: String::new(),
                color: REFERENCE,
                mark: Mark::Dashed,
                points: vec![(1.0, 16.2), (2.0, 562.1)],
                band: Vec::new(),
            }],
            true,
            None,
        );
        assert_eq!(range, 10.0..1000.0);
    }

    #[test]
    fn axis_numbers_carry_no_float_noise() {
        assert_eq!(axis_number(0.8000000000000002), "0.8");
        assert_eq!(axis_number(200.0), "200");
        assert_eq!(axis_number(-0.25), "-0.25");
    }

    #[test]
    fn a_figure_is_an_svg_document_with_its_legend() {
        let figure = Figure {
            id: "fig99",
            caption: "Fig. 99 — a test".into(),
            subtitle: subtitle(3),
            y_label: "reward".into(),
            x: XAxis::episodes(3),
            log_y: false,
            y_floor: Some(REWARD_FLOOR),
            series: vec![Series {
                label: "curve one".into(),
                color: RL,
                mark: Mark::Line { width: 2 },
                points: vec![(1.0, -5.0), (2.0, 0.5), (3.0, 0.9)],
                band: vec![(1.0, -6.0, -4.0), (2.0, 0.4, 0.6), (3.0, 0.8, 1.0)],
            }],
            secondary: None,
            legend: SeriesLabelPosition::LowerRight,
        };
        let svg = figure.to_svg().unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        assert!(svg.contains("curve one"));
        assert!(svg.contains("axis cut at -2 (lowest mean -5)"));
        assert!(svg.contains("<polygon"), "the band is drawn");
    }
}
