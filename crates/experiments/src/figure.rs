//! The reports' figures: plots drawn with `plotters` as SVG (axes, ticks, axis labels with units,
//! a legend where there is more than one series), each with its data as a CSV next to it, and
//! pictures (rendered scenes, reconstructions) as PNG panels laid out in an SVG with captions.
//!
//! Every figure is a value ([`LinePlot`], [`Panels`], [`BarChart`], [`HeatMap`],
//! [`PictureGrid`]) that renders to [`FigureFile`]s (name and bytes); [`write_files`] writes them
//! atomically through `nf-io`. SVG, not PNG, because text in a PNG needs a font rasteriser and a
//! font file (see `docs/ARCHITECTURE.md`): the SVG names a generic `sans-serif` family and the
//! viewer lays the text out.

mod picture;
mod plot;
mod table;

use std::path::Path;

#[cfg(test)]
pub(crate) use picture::embedded;
pub use picture::{Picture, PictureGrid, PictureRow, RgbImage};

/// One file of a figure: its name (relative to the report's folder) and its bytes.
#[derive(Clone, Debug)]
pub struct FigureFile {
    /// File name, e.g. `loss_curves.svg`.
    pub name: String,
    /// The file's bytes.
    pub bytes: Vec<u8>,
}

/// One axis: its label, unit included (e.g. `"time (s)"`), and whether it is logarithmic.
#[derive(Clone, Debug)]
pub struct Axis {
    /// Label with its unit in parentheses.
    pub label: String,
    /// Logarithmic scale (every value must then be positive; others are left out).
    pub log: bool,
}

impl Axis {
    /// A linear axis.
    pub fn linear(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            log: false,
        }
    }

    /// A logarithmic axis.
    pub fn log(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            log: true,
        }
    }
}

/// One named curve: (x, y) points in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// The points.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series of `points`.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
        }
    }
}

/// Curves on one pair of axes.
#[derive(Clone, Debug)]
pub struct LinePlot {
    /// Title drawn above the plot.
    pub title: String,
    /// Horizontal axis (linear).
    pub x: Axis,
    /// Vertical axis.
    pub y: Axis,
    /// The curves, drawn in the colours of [`PALETTE`] in this order.
    pub series: Vec<Series>,
}

/// Line plots in a grid sharing the series names (one legend, in the first panel).
#[derive(Clone, Debug)]
pub struct Panels {
    /// Title above the grid.
    pub title: String,
    /// Panels per row.
    pub columns: usize,
    /// The panels, row by row.
    pub plots: Vec<LinePlot>,
}

/// Grouped bars: one group per category on the x axis, one bar per series in each group.
#[derive(Clone, Debug)]
pub struct BarChart {
    /// Title drawn above the chart.
    pub title: String,
    /// Label of the categories' axis.
    pub x_label: String,
    /// The categories, in order along x.
    pub categories: Vec<String>,
    /// Label of the values' axis, unit included.
    pub y_label: String,
    /// (name, value per category) of each series, in the colours of [`PALETTE`].
    pub series: Vec<(String, Vec<f64>)>,
}

/// A matrix of values as coloured cells, white at `range.0` to dark blue at `range.1`.
#[derive(Clone, Debug)]
pub struct HeatMap {
    /// Title drawn above the map.
    pub title: String,
    /// Label of the columns' axis.
    pub x_label: String,
    /// Label of the rows' axis (row 0 at the bottom).
    pub y_label: String,
    /// What a cell's value is, unit included (the CSV's value column).
    pub value_label: String,
    /// The values, one `Vec` per row.
    pub values: Vec<Vec<f64>>,
    /// The values drawn white and dark blue; others are clamped.
    pub range: (f64, f64),
}

/// Series colours, in order (matplotlib's first six).
pub const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [23, 190, 207],
];

impl LinePlot {
    /// `<stem>.svg` (the plot) and `<stem>.csv` (every point: series, x, y).
    pub fn files(&self, stem: &str) -> crate::Result<Vec<FigureFile>> {
        Ok(vec![
            svg_file(stem, plot::line_svg(self, stem)?),
            csv_file(
                stem,
                table::series_csv(&self.x.label, &self.y.label, &self.series)?,
            ),
        ])
    }
}

impl Panels {
    /// `<stem>.svg` (the grid) and `<stem>.csv` (every point: panel, series, x, y).
    pub fn files(&self, stem: &str) -> crate::Result<Vec<FigureFile>> {
        Ok(vec![
            svg_file(stem, plot::panels_svg(self, stem)?),
            csv_file(stem, table::panels_csv(self)?),
        ])
    }
}

impl BarChart {
    /// `<stem>.svg` (the chart) and `<stem>.csv` (every bar: category, series, value).
    pub fn files(&self, stem: &str) -> crate::Result<Vec<FigureFile>> {
        Ok(vec![
            svg_file(stem, plot::bars_svg(self, stem)?),
            csv_file(stem, table::bars_csv(self)?),
        ])
    }
}

impl HeatMap {
    /// `<stem>.svg` (the map) and `<stem>.csv` (every cell: row, column, value).
    pub fn files(&self, stem: &str) -> crate::Result<Vec<FigureFile>> {
        Ok(vec![
            svg_file(stem, plot::heatmap_svg(self, stem)?),
            csv_file(stem, table::heatmap_csv(self)?),
        ])
    }
}

impl PictureGrid {
    /// `<stem>.svg`: the pictures as embedded PNGs with their captions.
    pub fn files(&self, stem: &str) -> crate::Result<Vec<FigureFile>> {
        Ok(vec![svg_file(stem, picture::grid_svg(self, stem)?)])
    }
}

fn svg_file(stem: &str, svg: String) -> FigureFile {
    FigureFile {
        name: format!("{stem}.svg"),
        bytes: svg.into_bytes(),
    }
}

fn csv_file(stem: &str, bytes: Vec<u8>) -> FigureFile {
    FigureFile {
        name: format!("{stem}.csv"),
        bytes,
    }
}

/// Writes every file into `dir` (created if missing), each atomically.
pub fn write_files(dir: &Path, files: &[FigureFile]) -> crate::Result<()> {
    for f in files {
        nf_io::write_atomic(&dir.join(&f.name), &f.bytes)?;
    }
    Ok(())
}

/// A plotters error while drawing the figure `figure`.
fn drawing_error(figure: &str, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::Figure {
        figure: figure.to_string(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plot_is_written_as_its_svg_and_the_csv_of_its_points() {
        let plot = LinePlot {
            title: "loss".into(),
            x: Axis::linear("epoch"),
            y: Axis::log("loss (1, log scale)"),
            series: vec![Series::new("handle model", vec![(0.0, 2.0), (1.0, 1.0)])],
        };
        let files = plot.files("loss_curves").unwrap();
        let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["loss_curves.svg", "loss_curves.csv"]);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("figures");
        write_files(&out, &files).unwrap();
        let svg = std::fs::read_to_string(out.join("loss_curves.svg")).unwrap();
        assert!(svg.contains("loss (1, log scale)") && svg.contains("epoch"));
        let csv = std::fs::read_to_string(out.join("loss_curves.csv")).unwrap();
        assert_eq!(
            csv,
            "series,epoch,\"loss (1, log scale)\"\nhandle model,0,2\nhandle model,1,1\n"
        );
    }
}
