//! The grasp-transfer report's figures: the loss curves (a `crate::figure` plot) and an
//! orthographic picture of a cloud with grasps (rasterised with tiny-skia, captioned in the
//! report).

use grasp_transfer::PartModel;
use grasp_transfer::parts::Part;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::figure::{Axis, LinePlot, Series};
use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// Colours used for series and grasps, in order.
pub const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(rgb[0], rgb[1], rgb[2], alpha));
    p.anti_alias = true;
    p
}

/// The total training loss of each part model per epoch, on a logarithmic axis.
pub fn loss_curves(models: &[(Part, PartModel, f64)]) -> LinePlot {
    LinePlot {
        title: "Part models: training loss".into(),
        x: Axis::linear("epoch"),
        y: Axis::log("total training loss (unitless, log scale)"),
        series: models
            .iter()
            .map(|(part, m, _)| {
                let pts = m.history.iter().map(|s| (s.epoch as f64, s.loss)).collect();
                Series::new(format!("{} model", part.name()), pts)
            })
            .collect(),
    }
}

/// An orthographic view from `view_dir` (pointing from the scene to the viewer): `cloud` as grey
/// dots shaded by depth, `highlight` (a reconstructed surface) as translucent blue dots, each grasp as the open hand's box edges in its colour, and optional
/// ground-truth frames as short RGB axes. Returns PNG bytes.
pub fn grasp_view(
    cloud: &[Point3<f64>],
    highlight: &[Point3<f64>],
    grasps: &[(Isometry3<f64>, [u8; 3])],
    frames: &[Isometry3<f64>],
    view_dir: Vector3<f64>,
    size: u32,
) -> crate::Result<Vec<u8>> {
    let mut pm = Pixmap::new(size, size).ok_or(crate::Error::FigureSize {
        width: size,
        height: size,
    })?;
    pm.fill(Color::WHITE);
    let d = view_dir.normalize();
    let right = Vector3::z()
        .cross(&d)
        .try_normalize(1e-9)
        .unwrap_or(Vector3::x());
    let up = d.cross(&right);
    let proj = |p: &Point3<f64>| (p.coords.dot(&right), p.coords.dot(&up), p.coords.dot(&d));
    let mut corners: Vec<Point3<f64>> = cloud.to_vec();
    corners.extend_from_slice(highlight);
    for (g, _) in grasps {
        for b in grasp_transfer::gripper::box_corners(g) {
            corners.extend(b);
        }
    }
    if corners.is_empty() {
        return Ok(pm.encode_png()?);
    }
    let (mut x0, mut x1, mut y0, mut y1, mut z0, mut z1) =
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &corners {
        let (x, y, z) = proj(p);
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
        z0 = z0.min(z);
        z1 = z1.max(z);
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-6) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let s = size as f64;
    let to_px = |p: &Point3<f64>| {
        let (x, y, _) = proj(p);
        (
            (((x - cx) / span + 0.5) * s) as f32,
            (((cy - y) / span + 0.5) * s) as f32,
        )
    };
    // Far points first so near ones are drawn on top.
    let mut order: Vec<usize> = (0..cloud.len()).collect();
    order.sort_by(|&a, &b| proj(&cloud[a]).2.total_cmp(&proj(&cloud[b]).2));
    for i in order {
        let (px, py) = to_px(&cloud[i]);
        let t = ((proj(&cloud[i]).2 - z0) / (z1 - z0).max(1e-9)).clamp(0.0, 1.0);
        let g = (190.0 - 130.0 * t) as u8;
        if let Some(r) = Rect::from_xywh(px - 1.0, py - 1.0, 2.5, 2.5) {
            pm.fill_rect(r, &paint([g, g, g], 255), Transform::identity(), None);
        }
    }
    for p in highlight {
        let (px, py) = to_px(p);
        if let Some(r) = Rect::from_xywh(px - 1.0, py - 1.0, 2.0, 2.0) {
            pm.fill_rect(r, &paint([31, 119, 180], 160), Transform::identity(), None);
        }
    }
    let edges = [
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];
    for (g, rgb) in grasps {
        let mut pb = PathBuilder::new();
        for b in grasp_transfer::gripper::box_corners(g) {
            for (a, c) in edges {
                let (ax, ay) = to_px(&b[a]);
                let (bx, by) = to_px(&b[c]);
                pb.move_to(ax, ay);
                pb.line_to(bx, by);
            }
        }
        if let Some(path) = pb.finish() {
            let stroke = Stroke {
                width: 2.0,
                ..Stroke::default()
            };
            pm.stroke_path(
                &path,
                &paint(*rgb, 230),
                &stroke,
                Transform::identity(),
                None,
            );
        }
    }
    for f in frames {
        let o = f * Point3::origin();
        for (axis, rgb) in [
            (Vector3::x(), [230, 0, 0]),
            (Vector3::y(), [0, 170, 0]),
            (Vector3::z(), [0, 0, 230]),
        ] {
            let tip = o + f.rotation * axis * 0.03;
            let (ax, ay) = to_px(&o);
            let (bx, by) = to_px(&tip);
            let mut pb = PathBuilder::new();
            pb.move_to(ax, ay);
            pb.line_to(bx, by);
            if let Some(path) = pb.finish() {
                let stroke = Stroke {
                    width: 3.0,
                    ..Stroke::default()
                };
                pm.stroke_path(
                    &path,
                    &paint(rgb, 255),
                    &stroke,
                    Transform::identity(),
                    None,
                );
            }
        }
    }
    Ok(pm.encode_png()?)
}
