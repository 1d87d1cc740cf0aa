//! The data of each plot as CSV (the `csv` crate): one row per point, bar or cell, the header
//! naming the columns after the plot's axes, units included.

use super::{BarChart, HeatMap, Panels, Series};

/// Writes `rows` under `header` into bytes.
fn to_csv(figure: &str, header: &[&str], rows: Vec<Vec<String>>) -> crate::Result<Vec<u8>> {
    let error = |e: &dyn std::fmt::Display| crate::Error::Csv {
        figure: figure.to_string(),
        message: e.to_string(),
    };
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header).map_err(|e| error(&e))?;
    for row in rows {
        w.write_record(&row).map_err(|e| error(&e))?;
    }
    w.into_inner().map_err(|e| error(&e))
}

/// A number in full precision (Rust's shortest round-trip form), so the CSV gives back exactly
/// the value drawn.
fn num(v: f64) -> String {
    v.to_string()
}

/// Columns `series, <x>, <y>`: every point of every series.
pub(super) fn series_csv(x: &str, y: &str, series: &[Series]) -> crate::Result<Vec<u8>> {
    let rows = series
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .map(|&(px, py)| vec![s.name.clone(), num(px), num(py)])
        })
        .collect();
    to_csv(x, &["series", x, y], rows)
}

/// Columns `panel, series, x, y` (the axis labels of each panel are its own; the header names the
/// first panel's).
pub(super) fn panels_csv(p: &Panels) -> crate::Result<Vec<u8>> {
    let (x, y) = p
        .plots
        .first()
        .map(|f| (f.x.label.as_str(), f.y.label.as_str()))
        .unwrap_or(("x", "y"));
    let rows = p
        .plots
        .iter()
        .flat_map(|plot| {
            plot.series.iter().flat_map(move |s| {
                s.points.iter().map(move |&(px, py)| {
                    vec![plot.title.clone(), s.name.clone(), num(px), num(py)]
                })
            })
        })
        .collect();
    to_csv(&p.title, &["panel", "series", x, y], rows)
}

/// Columns `<x label>, series, <y label>`: every bar.
pub(super) fn bars_csv(b: &BarChart) -> crate::Result<Vec<u8>> {
    let rows = b
        .series
        .iter()
        .flat_map(|(name, values)| {
            b.categories
                .iter()
                .zip(values)
                .map(|(c, &v)| vec![c.clone(), name.clone(), num(v)])
        })
        .collect();
    to_csv(&b.title, &[&b.x_label, "series", &b.y_label], rows)
}

/// Columns `<y label>, <x label>, <value label>`: every cell (row and column indices).
pub(super) fn heatmap_csv(h: &HeatMap) -> crate::Result<Vec<u8>> {
    let rows = h
        .values
        .iter()
        .enumerate()
        .flat_map(|(r, row)| {
            row.iter()
                .enumerate()
                .map(move |(c, &v)| vec![r.to_string(), c.to_string(), num(v)])
        })
        .collect();
    to_csv(&h.title, &[&h.y_label, &h.x_label, &h.value_label], rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads a CSV back with the `csv` crate: header and records.
    pub(crate) fn read(bytes: &[u8]) -> (Vec<String>, Vec<Vec<String>>) {
        let mut r = csv::Reader::from_reader(bytes);
        let header = r.headers().unwrap().iter().map(String::from).collect();
        let rows = r
            .records()
            .map(|rec| rec.unwrap().iter().map(String::from).collect())
            .collect();
        (header, rows)
    }

    #[test]
    fn the_series_csv_holds_exactly_the_points_given() {
        // Awkward values: a name with a comma and a quote, a value with no short decimal form.
        let series = vec![
            Series::new("a, \"b\"", vec![(0.0, 0.1 + 0.2), (1.0, -3.5e-9)]),
            Series::new("c", vec![(2.5, 1e300)]),
        ];
        let bytes = series_csv("epoch", "loss (1)", &series).unwrap();
        let (header, rows) = read(&bytes);
        assert_eq!(header, ["series", "epoch", "loss (1)"]);
        let back: Vec<(String, f64, f64)> = rows
            .iter()
            .map(|r| (r[0].clone(), r[1].parse().unwrap(), r[2].parse().unwrap()))
            .collect();
        let given: Vec<(String, f64, f64)> = series
            .iter()
            .flat_map(|s| s.points.iter().map(|&(x, y)| (s.name.clone(), x, y)))
            .collect();
        assert_eq!(back, given);
    }

    #[test]
    fn the_bars_csv_holds_every_bar_under_its_category_and_series() {
        let b = BarChart {
            title: "e".into(),
            x_label: "test scene".into(),
            categories: vec!["s0".into(), "s1".into()],
            y_label: "error (°)".into(),
            series: vec![
                ("NFMP".into(), vec![1.5, 2.0]),
                ("CNMP".into(), vec![f64::NAN, 4.0]),
            ],
        };
        let (header, rows) = read(&bars_csv(&b).unwrap());
        assert_eq!(header, ["test scene", "series", "error (°)"]);
        assert_eq!(
            rows,
            [
                ["s0", "NFMP", "1.5"],
                ["s1", "NFMP", "2"],
                ["s0", "CNMP", "NaN"],
                ["s1", "CNMP", "4"]
            ]
        );
    }

    #[test]
    fn the_panels_csv_names_the_panel_of_each_point() {
        let plot = |title: &str, y: f64| super::super::LinePlot {
            title: title.into(),
            x: super::super::Axis::linear("t (s)"),
            y: super::super::Axis::linear("q (rad)"),
            series: vec![Series::new("truth", vec![(0.0, y)])],
        };
        let p = Panels {
            title: "joints".into(),
            columns: 2,
            plots: vec![plot("joint 1", 0.5), plot("joint 2", -1.0)],
        };
        let (header, rows) = read(&panels_csv(&p).unwrap());
        assert_eq!(header, ["panel", "series", "t (s)", "q (rad)"]);
        assert_eq!(
            rows,
            [
                ["joint 1", "truth", "0", "0.5"],
                ["joint 2", "truth", "0", "-1"]
            ]
        );
    }

    #[test]
    fn the_heatmap_csv_lists_every_cell_by_row_and_column() {
        let h = HeatMap {
            title: "w".into(),
            x_label: "demo".into(),
            y_label: "scene".into(),
            value_label: "weight (1)".into(),
            values: vec![vec![0.25, 0.75], vec![1.0, 0.0], vec![0.5, 0.5]],
            range: (0.0, 1.0),
        };
        let (header, rows) = read(&heatmap_csv(&h).unwrap());
        assert_eq!(header, ["scene", "demo", "weight (1)"]);
        assert_eq!(rows.len(), 6);
        assert_eq!(rows[3], ["1", "1", "0"]);
        assert_eq!(rows[1], ["0", "1", "0.75"]);
    }
}
