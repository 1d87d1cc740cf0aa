//! The pictures of one physics trial: before (the open hand at the grasp, the object settled)
//! and after (the end of the hold), as orthographic silhouettes at one common scale
//! (rasterised with tiny-skia; `crate::figure` lays them out with their captions).

use grasp_sim::{Hand, ObjectShape, Snapshot, Trial, hand_points, object_points};
use nalgebra::{Isometry3, Point3, Vector3};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Transform};

use crate::figure::RgbImage;

fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(rgb[0], rgb[1], rgb[2], alpha));
    p.anti_alias = true;
    p
}

/// 2-D convex hull (Andrew's monotone chain), counter-clockwise.
fn hull_2d(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// The shapes of one moment: object parts and hand shapes as world points.
fn moment(
    hand: &Hand,
    object: &ObjectShape,
    s: &Snapshot,
) -> (Vec<Vec<Point3<f64>>>, Vec<Vec<Point3<f64>>>) {
    (
        object_points(object, &s.world_from_object),
        hand_points(hand, &s.world_from_grasp, s.finger_travel_m),
    )
}

/// The viewing axes: `right` along the grasp's closing axis made horizontal (world x when the
/// closing axis is vertical), `up` along world z; the view looks along `up × right`.
fn view_axes(world_from_grasp: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let c = world_from_grasp.rotation * Vector3::z();
    let h = Vector3::new(c.x, c.y, 0.0);
    let right = if h.norm() > 0.2 {
        h.normalize()
    } else {
        Vector3::x()
    };
    (right, Vector3::z())
}

/// The pictures of `trial` of `hand` on `object`: before closing and at the end (the before
/// picture twice when the trial was flagged and not simulated), each `size` × `size` pixels at
/// one common scale; blue: the object's convex parts, red: the hand, grey: the table top.
pub fn trial_pictures(
    hand: &Hand,
    object: &ObjectShape,
    trial: &Trial,
    size: u32,
) -> crate::Result<[RgbImage; 2]> {
    let after = trial.after.as_ref().unwrap_or(&trial.before);
    let (right, up) = view_axes(&trial.before.world_from_grasp);
    let project = |p: &Point3<f64>| (p.coords.dot(&right), p.coords.dot(&up));
    let moments = [
        moment(hand, object, &trial.before),
        moment(hand, object, after),
    ];
    // One scale for both panels, fitted to everything drawn and the table top.
    let (mut lo, mut hi) = ((f64::INFINITY, 0.0f64), (f64::NEG_INFINITY, 0.0f64));
    for (obj, hnd) in &moments {
        for p in obj.iter().chain(hnd.iter()).flatten() {
            let (u, v) = project(p);
            lo = (lo.0.min(u), lo.1.min(v));
            hi = (hi.0.max(u), hi.1.max(v));
        }
    }
    if !(lo.0.is_finite() && hi.0.is_finite()) {
        return Err(crate::Error::NothingToDraw {
            what: "trial shapes",
        });
    }
    let margin = 0.02;
    let (lo, hi) = (
        (lo.0 - margin, lo.1 - margin),
        (hi.0 + margin, hi.1 + margin),
    );
    let span = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-3);
    let s = size as f64 / span;
    let mut pictures = Vec::with_capacity(2);
    for (obj, hnd) in &moments {
        let mut pm = Pixmap::new(size, size).ok_or(crate::Error::FigureSize {
            width: size,
            height: size,
        })?;
        pm.fill(Color::WHITE);
        let x0 = 0.0;
        let to_px = |(u, v): (f64, f64)| {
            (
                (x0 + (u - lo.0) * s) as f32,
                (size as f64 - (v - lo.1) * s) as f32,
            )
        };
        // The table top z = 0.
        let (_, ty) = to_px((0.0, 0.0));
        if let Some(r) = Rect::from_xywh(x0 as f32, ty, size as f32, (size as f32 - ty).max(1.0)) {
            pm.fill_rect(r, &paint([225, 225, 225], 255), Transform::identity(), None);
        }
        for (group, colour) in [(obj, [31u8, 119, 180]), (hnd, [214, 39, 40])] {
            for shape in group.iter() {
                let hull = hull_2d(shape.iter().map(project).collect());
                let mut pb = PathBuilder::new();
                for (i, q) in hull.iter().enumerate() {
                    let (x, y) = to_px(*q);
                    if i == 0 {
                        pb.move_to(x, y);
                    } else {
                        pb.line_to(x, y);
                    }
                }
                pb.close();
                if let Some(path) = pb.finish() {
                    pm.fill_path(
                        &path,
                        &paint(colour, 150),
                        FillRule::Winding,
                        Transform::identity(),
                        None,
                    );
                }
            }
        }
        pictures.push(rgb(&pm)?);
    }
    let [before, after]: [RgbImage; 2] =
        pictures
            .try_into()
            .map_err(|_| crate::Error::NothingToDraw {
                what: "trial moments",
            })?;
    Ok([before, after])
}

/// The opaque pixmap as 8-bit RGB.
fn rgb(pm: &Pixmap) -> crate::Result<RgbImage> {
    let rgb = pm
        .pixels()
        .iter()
        .flat_map(|p| {
            let c = p.demultiply();
            [c.red(), c.green(), c.blue()]
        })
        .collect();
    RgbImage::new(pm.width() as usize, pm.height() as usize, rgb)
}

#[cfg(test)]
mod tests {
    use super::hull_2d;

    #[test]
    fn hull_of_a_square_with_inner_points_is_its_corners() {
        let pts = vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
            (0.2, 0.7),
        ];
        let h = hull_2d(pts);
        assert_eq!(h.len(), 4);
        for c in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
            assert!(h.contains(&c));
        }
    }
}
