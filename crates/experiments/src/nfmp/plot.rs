//! The NFMP report's figures as `crate::figure` values: joint trajectories per joint, per-scene
//! errors, the blending weights, and the scenes beside their reconstructions.

use nfmp::{SceneImage, Trajectory};

use crate::figure::{
    Axis, BarChart, HeatMap, LinePlot, Panels, Picture, PictureGrid, PictureRow, RgbImage, Series,
};

/// One panel per joint: `(name, trajectory)` of each series (truth first) against time.
pub fn joint_panels(title: &str, series: &[(&str, &Trajectory)]) -> Panels {
    let dof = series.first().map_or(0, |(_, t)| t.dof());
    let plots = (0..dof)
        .map(|j| LinePlot {
            title: format!("joint {}", j + 1),
            x: Axis::linear("time t (0 to 1 in the benchmarks)"),
            y: Axis::linear(format!("q{} (rad)", j + 1)),
            series: series
                .iter()
                .map(|(name, tr)| {
                    let q = tr.q().iter().skip(j).step_by(tr.dof().max(1));
                    Series::new(*name, tr.t().iter().copied().zip(q.copied()).collect())
                })
                .collect(),
        })
        .collect();
    Panels {
        title: title.to_string(),
        columns: 4,
        plots,
    }
}

/// Grouped bars: each method's mean joint error on each scene (`errors[method]`, degrees).
pub fn error_bars(title: &str, scenes: &[String], errors: &[(String, Vec<f64>)]) -> BarChart {
    BarChart {
        title: title.to_string(),
        x_label: "test scene".into(),
        categories: scenes.to_vec(),
        y_label: "mean joint error (°)".into(),
        series: errors.to_vec(),
    }
}

/// The blending weights: one row per scene, one column per training demonstration.
pub fn weights_map(title: &str, weights: &[Vec<f32>]) -> HeatMap {
    HeatMap {
        title: title.to_string(),
        x_label: "training demonstration (index)".into(),
        y_label: "test scene (index)".into(),
        value_label: "blending weight (convex, 0 to 1)".into(),
        values: weights
            .iter()
            .map(|r| r.iter().map(|&w| f64::from(w)).collect())
            .collect(),
        range: (0.0, 1.0),
    }
}

fn rgb(s: &SceneImage) -> crate::Result<RgbImage> {
    let bytes = (0..s.height)
        .flat_map(|r| (0..s.width).map(move |c| s.pixel(r, c)))
        .flatten()
        .collect();
    RgbImage::new(s.width, s.height, bytes)
}

/// Ground-truth scenes over their reconstructions, captioned with the scenes' names.
pub fn scene_grid(
    title: &str,
    names: &[&str],
    truth: &[&SceneImage],
    reconstructions: &[SceneImage],
) -> crate::Result<PictureGrid> {
    let row = |caption: &str, images: Vec<&SceneImage>| -> crate::Result<PictureRow> {
        Ok(PictureRow {
            caption: caption.to_string(),
            pictures: images
                .into_iter()
                .zip(names)
                .map(|(s, name)| {
                    Ok(Picture {
                        caption: name.to_string(),
                        image: rgb(s)?,
                    })
                })
                .collect::<crate::Result<_>>()?,
        })
    };
    let width = truth.first().map_or(1, |s| s.width.max(1));
    Ok(PictureGrid {
        title: title.to_string(),
        scale: (256 / width).max(1),
        rows: vec![
            row("ground truth", truth.to_vec())?,
            row(
                "NFMP: the scene decoded from the fitted convex code",
                reconstructions.iter().collect(),
            )?,
        ],
    })
}
