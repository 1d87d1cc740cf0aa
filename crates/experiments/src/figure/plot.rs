//! The plots, drawn with `plotters` on its SVG backend: line plots (linear or logarithmic y),
//! grids of line plots, grouped bars and heat maps with a colour scale.

use std::ops::Range;

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{BarChart, HeatMap, LinePlot, PALETTE, Panels, Series, drawing_error};

const FONT: &str = "sans-serif";

type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;
type SvgDrawn = Result<(), DrawingAreaErrorKind<std::io::Error>>;

/// A tick label: the value rounded to 9 decimals in Rust's shortest form (`50`, not `50.0`).
fn tick(v: &f64) -> String {
    let r = (v * 1e9).round() / 1e9;
    if r == 0.0 {
        "0".to_string()
    } else {
        format!("{r}")
    }
}

fn colour(k: usize) -> RGBColor {
    let [r, g, b] = PALETTE[k % PALETTE.len()];
    RGBColor(r, g, b)
}

/// `lo..hi` widened by `pad` of its span on each side, or by 0.5 when it is a single value.
fn padded(lo: f64, hi: f64, pad: f64) -> Range<f64> {
    if hi > lo {
        let d = (hi - lo) * pad;
        (lo - d)..(hi + d)
    } else {
        (lo - 0.5)..(hi + 0.5)
    }
}

/// Whether a point is drawn: finite, and positive on a logarithmic y axis.
fn drawn(p: &(f64, f64), log_y: bool) -> bool {
    p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0)
}

/// The x and y ranges of the drawn points (a default where there are none).
fn bounds(series: &[Series], log_y: bool) -> (Range<f64>, Range<f64>) {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|p| drawn(p, log_y))
        .collect();
    let fold = |f: fn(&(f64, f64)) -> f64| {
        pts.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    if pts.is_empty() {
        return (0.0..1.0, if log_y { 0.1..1.0 } else { 0.0..1.0 });
    }
    let (x0, x1) = fold(|p| p.0);
    let (y0, y1) = fold(|p| p.1);
    let x = if x1 > x0 { x0..x1 } else { padded(x0, x1, 0.0) };
    let y = if log_y {
        let (a, b) = if y1 > y0 {
            (y0, y1)
        } else {
            (y0 / 2.0, y1 * 2.0)
        };
        (a / 1.25)..(b * 1.25)
    } else {
        padded(y0, y1, 0.05)
    };
    (x, y)
}

/// Draws `p` into `area`; the legend only when `legend` and there is more than one series.
fn lines_into<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &LinePlot,
    legend: bool,
) -> Drawn<DB> {
    let (x, y) = bounds(&p.series, p.y.log);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&p.title, (FONT, 16))
        .margin(8)
        .x_label_area_size(40)
        .y_label_area_size(64);
    if p.y.log {
        let chart = builder.build_cartesian_2d(x, y.log_scale())?;
        curves(chart, p, legend)
    } else {
        let chart = builder.build_cartesian_2d(x, y)?;
        curves(chart, p, legend)
    }
}

/// The right-hand corner with fewer points near it (upper right on a tie): of the points in the
/// right third of the x range, those in the top and in the bottom third of the y range
/// (logarithmic y measured in decades).
fn legend_corner(series: &[Series], log_y: bool) -> SeriesLabelPosition {
    let (x, y) = bounds(series, log_y);
    let fy = |v: f64| if log_y { v.log10() } else { v };
    let (y0, y1) = (fy(y.start), fy(y.end));
    let (mut top, mut bottom) = (0, 0);
    for q in series
        .iter()
        .flat_map(|s| &s.points)
        .filter(|q| drawn(q, log_y))
    {
        let u = (q.0 - x.start) / (x.end - x.start).max(f64::MIN_POSITIVE);
        let v = (fy(q.1) - y0) / (y1 - y0).max(f64::MIN_POSITIVE);
        if u > 2.0 / 3.0 {
            top += usize::from(v > 2.0 / 3.0);
            bottom += usize::from(v < 1.0 / 3.0);
        }
    }
    if bottom < top {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    }
}

/// Axes, curves and legend of a line plot on a built chart (linear or logarithmic y).
fn curves<'a, DB, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    p: &LinePlot,
    legend: bool,
) -> Drawn<DB>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .x_desc(p.x.label.as_str())
        .y_desc(p.y.label.as_str())
        .label_style((FONT, 11))
        .axis_desc_style((FONT, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (k, s) in p.series.iter().enumerate() {
        let c = colour(k);
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|q| drawn(q, p.y.log))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    if legend && p.series.len() > 1 {
        chart
            .configure_series_labels()
            .position(legend_corner(&p.series, p.y.log))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 11))
            .draw()?;
    }
    Ok(())
}

/// Renders an SVG of `size` pixels with `draw` and returns its text.
fn svg(
    figure: &str,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> SvgDrawn,
) -> crate::Result<String> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| drawing_error(figure, e))?;
        draw(&root).map_err(|e| drawing_error(figure, e))?;
        root.present().map_err(|e| drawing_error(figure, e))?;
    }
    Ok(text)
}

/// The SVG of one line plot.
pub(super) fn line_svg(p: &LinePlot, figure: &str) -> crate::Result<String> {
    svg(figure, (720, 420), |root| lines_into(root, p, true))
}

/// The SVG of a grid of line plots, the legend in the first panel.
pub(super) fn panels_svg(p: &Panels, figure: &str) -> crate::Result<String> {
    let cols = p.columns.clamp(1, p.plots.len().max(1));
    let rows = p.plots.len().div_ceil(cols).max(1);
    let size = (cols as u32 * 340, rows as u32 * 250 + 30);
    // The legend goes into the first empty cell, or into the first panel when there is none.
    let spare = p.plots.len() < rows * cols;
    svg(figure, size, |root| {
        let inner = root.titled(&p.title, (FONT, 18))?;
        let areas = inner.split_evenly((rows, cols));
        for (k, (area, plot)) in areas.iter().zip(&p.plots).enumerate() {
            lines_into(area, plot, k == 0 && !spare)?;
        }
        if let (true, Some(area), Some(first)) = (spare, areas.get(p.plots.len()), p.plots.first())
        {
            legend_cell(area, &first.series)?;
        }
        Ok(())
    })
}

/// A legend alone in `area`: a line sample and the name of each series.
fn legend_cell<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, series: &[Series]) -> Drawn<DB> {
    for (k, s) in series.iter().enumerate() {
        let (x, y) = (30, 40 + 22 * k as i32);
        let c = colour(k);
        area.draw(&PathElement::new(
            vec![(x, y), (x + 24, y)],
            c.stroke_width(2),
        ))?;
        area.draw(&Text::new(
            s.name.as_str(),
            (x + 32, y - 7),
            (FONT, 13).into_font().color(&BLACK),
        ))?;
    }
    Ok(())
}

/// The category under an integer tick (blank between ticks and between labelled categories).
/// Every `every`-th category is labelled, so that labels do not overlap.
fn category_at(categories: &[String], every: usize, v: f64) -> String {
    let i = v.round();
    if (v - i).abs() < 1e-6
        && i >= 0.0
        && (i as usize) < categories.len()
        && (i as usize).is_multiple_of(every.max(1))
    {
        categories[i as usize].clone()
    } else {
        String::new()
    }
}

/// The SVG of grouped bars (non-finite values are not drawn).
pub(super) fn bars_svg(b: &BarChart, figure: &str) -> crate::Result<String> {
    let n = b.categories.len().max(1);
    let m = b.series.len().max(1);
    let vals = b
        .series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = vals.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let y = padded(lo, if hi > lo { hi } else { lo + 1.0 }, 0.06);
    // Headroom above the bars for the legend (about 17 px a series of the ~330 px plot).
    let room = if b.series.len() > 1 {
        (m as f64 * 17.0 + 16.0) / 330.0
    } else {
        0.0
    };
    let top = y.end.max(0.0) + (y.end - y.start) * room / (1.0 - room).max(0.2);
    let y = (if lo >= 0.0 { 0.0 } else { y.start })..top;
    let width = (120 + n * (m * 6 + 8)).clamp(640, 1400) as u32;
    // Label every `every`-th category: a label needs about 6.5 px a character plus a gap.
    let widest = b
        .categories
        .iter()
        .map(|c| c.chars().count())
        .max()
        .unwrap_or(1);
    let per = (width as f64 - 90.0) / n as f64;
    let every = ((widest as f64 * 6.5 + 8.0) / per).ceil().max(1.0) as usize;
    svg(figure, (width, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(&b.title, (FONT, 16))
            .margin(8)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), y)?;
        let label = |v: &f64| category_at(&b.categories, every, *v);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n.min(40))
            .x_label_formatter(&label)
            .y_label_formatter(&tick)
            .x_desc(b.x_label.as_str())
            .y_desc(b.y_label.as_str())
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let w = 0.8 / m as f64;
        for (k, (name, values)) in b.series.iter().enumerate() {
            let c = colour(k);
            let bars = values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, &v)| {
                    let x0 = i as f64 - 0.4 + k as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, v)], c.filled())
                });
            chart
                .draw_series(bars)?
                .label(name.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        if b.series.len() > 1 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 11))
                .draw()?;
        }
        Ok(())
    })
}

/// White at 0 to dark blue at 1.
fn blue(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0))
}

/// The SVG of a heat map with its colour scale on the right.
pub(super) fn heatmap_svg(h: &HeatMap, figure: &str) -> crate::Result<String> {
    let rows = h.values.len().max(1);
    let cols = h.values.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let (lo, hi) = h.range;
    let span = if hi > lo { hi - lo } else { 1.0 };
    let t = |v: f64| (v - lo) / span;
    let ticks = |n: usize, v: &f64, n_max: usize| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n_max.max(n) {
            format!("{i}")
        } else {
            String::new()
        }
    };
    let width = (cols as u32 * 18 + 250).clamp(560, 1400);
    let height = (rows as u32 * 18 + 130).clamp(320, 1200);
    svg(figure, (width, height), |root| {
        let (map_area, scale_area) = root.split_horizontally(width - 150);
        let mut chart = ChartBuilder::on(&map_area)
            .caption(&h.title, (FONT, 16))
            .margin(8)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5..(cols as f64 - 0.5), -0.5..(rows as f64 - 0.5))?;
        let xf = |v: &f64| ticks(cols, v, cols);
        let yf = |v: &f64| ticks(rows, v, rows);
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(cols.min(25))
            .y_labels(rows.min(25))
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .x_desc(h.x_label.as_str())
            .y_desc(h.y_label.as_str())
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 13))
            .draw()?;
        chart.draw_series(h.values.iter().enumerate().flat_map(|(r, row)| {
            row.iter().enumerate().map(move |(c, &v)| {
                let (x, y) = (c as f64, r as f64);
                Rectangle::new(
                    [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                    blue(t(v)).filled(),
                )
            })
        }))?;
        // The colour scale: a column of the colours with the values' axis.
        let mut scale = ChartBuilder::on(&scale_area)
            .margin_top(36)
            .margin_bottom(52)
            .margin_right(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..1.0, lo..(lo + span))?;
        scale
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_formatter(&tick)
            .y_desc(h.value_label.as_str())
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 13))
            .draw()?;
        let steps = 64;
        scale.draw_series((0..steps).map(|i| {
            let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
            Rectangle::new(
                [(0.0, lo + a * span), (1.0, lo + b * span)],
                blue((a + b) / 2.0).filled(),
            )
        }))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::Axis;
    use super::*;

    fn plot(log: bool, series: Vec<Series>) -> LinePlot {
        LinePlot {
            title: "training".into(),
            x: Axis::linear("epoch (1)"),
            y: if log {
                Axis::log("loss (1, log scale)")
            } else {
                Axis::linear("angle (rad)")
            },
            series,
        }
    }

    #[test]
    fn a_line_plot_has_its_axis_labels_ticks_and_a_legend_of_every_series() {
        let series = vec![
            Series::new("handle model", vec![(0.0, 10.0), (1.0, 1.0), (2.0, 0.1)]),
            Series::new("rim model", vec![(0.0, 5.0), (1.0, 0.5), (2.0, 0.05)]),
        ];
        for log in [false, true] {
            let text = line_svg(&plot(log, series.clone()), "t").unwrap();
            assert!(text.starts_with("<svg"), "{text}");
            for s in ["training", "epoch (1)", "handle model", "rim model"] {
                assert!(text.contains(s), "`{s}` missing (log {log})");
            }
            assert!(text.contains(if log {
                "loss (1, log scale)"
            } else {
                "angle (rad)"
            }));
            // Ticks: the x axis spans 0..2, so its labels include 0 and 2.
            let texts = text.matches("<text").count();
            assert!(texts >= 2 + 2 + 4, "{texts} text elements (log {log})");
            // One polyline per series (plus the two legend samples).
            assert!(text.matches("<polyline").count() >= 2, "(log {log})");
        }
        // One series: no legend box.
        let one = line_svg(&plot(false, series[..1].to_vec()), "t").unwrap();
        assert!(!one.contains("handle model"), "a legend for one series");
    }

    #[test]
    fn the_legend_goes_to_the_emptier_right_corner() {
        let rising = vec![Series::new(
            "a",
            (0..10).map(|i| (i as f64, i as f64)).collect(),
        )];
        let falling = vec![Series::new(
            "a",
            (0..10).map(|i| (i as f64, -(i as f64))).collect(),
        )];
        assert_eq!(
            legend_corner(&rising, false),
            SeriesLabelPosition::LowerRight
        );
        assert_eq!(
            legend_corner(&falling, false),
            SeriesLabelPosition::UpperRight
        );
        // A decaying loss on a log axis ends low: upper right.
        let loss = vec![Series::new(
            "a",
            (0..10).map(|i| (i as f64, 10f64.powi(-i))).collect(),
        )];
        assert_eq!(legend_corner(&loss, true), SeriesLabelPosition::UpperRight);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(&50.0), "50");
        assert_eq!(tick(&2.5), "2.5");
        assert_eq!(tick(&0.001), "0.001");
        assert_eq!(tick(&(0.1 + 0.2)), "0.3");
        assert_eq!(tick(&-0.0), "0");
    }

    #[test]
    fn the_log_axis_leaves_out_non_positive_points_and_still_draws() {
        let s = vec![Series::new(
            "a",
            vec![(0.0, 1.0), (1.0, 0.0), (2.0, f64::NAN), (3.0, 0.01)],
        )];
        let (x, y) = bounds(&s, true);
        assert_eq!(x, 0.0..3.0);
        assert!(y.start > 0.0 && y.start < 0.01 && y.end > 1.0, "{y:?}");
        assert!(line_svg(&plot(true, s), "t").is_ok());
    }

    #[test]
    fn grouped_bars_name_their_categories_axes_and_series() {
        let b = BarChart {
            title: "errors".into(),
            x_label: "test scene".into(),
            categories: (0..4).map(|i| format!("s{i}")).collect(),
            y_label: "mean joint error (°)".into(),
            series: vec![
                ("NFMP".into(), vec![1.0, 2.0, 3.0, 4.0]),
                ("CNMP".into(), vec![2.0, f64::NAN, 1.0, 0.5]),
            ],
        };
        let text = bars_svg(&b, "b").unwrap();
        for s in [
            "errors",
            "test scene",
            "mean joint error (°)",
            "NFMP",
            "CNMP",
            "s0",
            "s3",
        ] {
            assert!(text.contains(s), "`{s}` missing");
        }
        // 7 finite bars + 2 legend swatches + the legend box and background.
        assert!(text.matches("<rect").count() >= 9);
    }

    #[test]
    fn a_heat_map_draws_one_cell_per_value_and_labels_its_scale() {
        let h = HeatMap {
            title: "weights".into(),
            x_label: "training demonstration".into(),
            y_label: "test scene".into(),
            value_label: "blending weight (1)".into(),
            values: vec![vec![0.0, 1.0, 0.5]; 2],
            range: (0.0, 1.0),
        };
        let text = heatmap_svg(&h, "h").unwrap();
        for s in [
            "weights",
            "training demonstration",
            "test scene",
            "blending weight (1)",
        ] {
            assert!(text.contains(s), "`{s}` missing");
        }
        // Six cells and 64 scale steps; the full weight's colour is there.
        assert!(text.matches("<rect").count() >= 6 + 64);
        assert!(text.contains("#08306B"), "dark blue cell missing");
    }

    #[test]
    fn panels_put_each_title_and_one_legend() {
        let s = vec![
            Series::new("truth", vec![(0.0, 0.0), (1.0, 1.0)]),
            Series::new("NFMP", vec![(0.0, 0.1), (1.0, 0.9)]),
        ];
        let p = Panels {
            title: "joints".into(),
            columns: 2,
            plots: (1..=3)
                .map(|j| LinePlot {
                    title: format!("joint {j}"),
                    ..plot(false, s.clone())
                })
                .collect(),
        };
        let text = panels_svg(&p, "p").unwrap();
        for s in ["joints", "joint 1", "joint 2", "joint 3"] {
            assert!(text.contains(s), "`{s}` missing");
        }
        assert_eq!(
            text.matches(">\ntruth\n<").count() + text.matches(">truth<").count(),
            1,
            "one legend"
        );
    }
}
