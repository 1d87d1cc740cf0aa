//! Small PNG figures for the NFMP report, drawn with tiny-skia (no text: captions live in REPORT.md).

use nfmp::SceneImage;
use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// Line colours of the methods, in report order: truth, NFMP, CNMP, CNN-CNMP, TP-ProMP.
pub const COLOURS: [[u8; 3]; 5] = [
    [20, 20, 20],
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [148, 103, 189],
];

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    p.anti_alias = true;
    p
}

fn canvas(w: u32, h: u32) -> crate::Result<Pixmap> {
    let mut pm = Pixmap::new(w, h).ok_or(crate::Error::FigureSize {
        width: w,
        height: h,
    })?;
    pm.fill(Color::WHITE);
    Ok(pm)
}

fn rect(pm: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, rgb: [u8; 3]) {
    if let Some(r) = Rect::from_xywh(x, y, w.max(0.5), h.max(0.5)) {
        pm.fill_rect(r, &paint(rgb), Transform::identity(), None);
    }
}

fn png(pm: &Pixmap) -> crate::Result<Vec<u8>> {
    Ok(pm.encode_png()?)
}

/// Rows of scene images (e.g. ground truth over reconstruction), each pixel drawn `scale × scale`.
pub fn scene_grid(rows: &[Vec<&SceneImage>], scale: usize) -> crate::Result<Vec<u8>> {
    let (w, h) = rows
        .first()
        .and_then(|r| r.first())
        .map(|s| (s.width, s.height))
        .ok_or(crate::Error::NothingToDraw { what: "scenes" })?;
    let gap = 4;
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let cw = (cols * (w * scale + gap) + gap) as u32;
    let ch = (rows.len() * (h * scale + gap) + gap) as u32;
    let mut pm = canvas(cw, ch)?;
    for (ri, row) in rows.iter().enumerate() {
        for (ci, img) in row.iter().enumerate() {
            let ox = gap + ci * (w * scale + gap);
            let oy = gap + ri * (h * scale + gap);
            for r in 0..img.height {
                for c in 0..img.width {
                    rect(
                        &mut pm,
                        (ox + c * scale) as f32,
                        (oy + r * scale) as f32,
                        scale as f32,
                        scale as f32,
                        img.pixel(r, c),
                    );
                }
            }
        }
    }
    png(&pm)
}

/// One panel per joint: each series (steps × dof, row-major) as a line, coloured by [`COLOURS`].
pub fn joint_panels(series: &[&[f64]], dof: usize) -> crate::Result<Vec<u8>> {
    let (pw, ph, gap) = (220.0f32, 140.0f32, 10.0f32);
    let cols = 4usize.min(dof);
    let rows = dof.div_ceil(cols);
    let mut pm = canvas(
        (cols as f32 * (pw + gap) + gap) as u32,
        (rows as f32 * (ph + gap) + gap) as u32,
    )?;
    for j in 0..dof {
        let ox = gap + (j % cols) as f32 * (pw + gap);
        let oy = gap + (j / cols) as f32 * (ph + gap);
        rect(&mut pm, ox, oy, pw, ph, [245, 245, 245]);
        let vals: Vec<f64> = series
            .iter()
            .flat_map(|s| s.iter().skip(j).step_by(dof).copied())
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = (hi - lo).max(1e-3);
        for (k, s) in series.iter().enumerate().rev() {
            let steps = s.len() / dof;
            let mut pb = PathBuilder::new();
            for i in 0..steps {
                let x = ox + 4.0 + (pw - 8.0) * i as f32 / (steps - 1).max(1) as f32;
                let y = oy + ph - 4.0 - (ph - 8.0) * ((s[i * dof + j] - lo) / span) as f32;
                if i == 0 {
                    pb.move_to(x, y);
                } else {
                    pb.line_to(x, y);
                }
            }
            if let Some(path) = pb.finish() {
                let stroke = Stroke {
                    width: if k == 0 { 2.5 } else { 1.5 },
                    ..Stroke::default()
                };
                pm.stroke_path(
                    &path,
                    &paint(COLOURS[k % COLOURS.len()]),
                    &stroke,
                    Transform::identity(),
                    None,
                );
            }
        }
    }
    png(&pm)
}

/// Grouped bars: `values[method][scene]` (degrees), methods coloured by [`COLOURS`] from index 1.
pub fn grouped_bars(values: &[Vec<f64>]) -> crate::Result<Vec<u8>> {
    let scenes = values.iter().map(Vec::len).max().unwrap_or(0);
    let m = values.len().max(1);
    let bw = 4.0f32;
    let gw = bw * m as f32 + 4.0;
    let h = 240.0f32;
    let w = gw * scenes as f32 + 20.0;
    let mut pm = canvas(w as u32, h as u32 + 20)?;
    let top = values.iter().flatten().copied().fold(1e-6, f64::max);
    // Horizontal grid line every 5 degrees.
    let mut g = 0.0;
    while g <= top {
        let y = 10.0 + h - h * (g / top) as f32;
        rect(&mut pm, 0.0, y, w, 1.0, [225, 225, 225]);
        g += 5.0;
    }
    for (k, vals) in values.iter().enumerate() {
        for (s, &v) in vals.iter().enumerate() {
            let bh = h * (v / top) as f32;
            rect(
                &mut pm,
                10.0 + s as f32 * gw + k as f32 * bw,
                10.0 + h - bh,
                bw,
                bh,
                COLOURS[(k + 1) % COLOURS.len()],
            );
        }
    }
    png(&pm)
}

/// A heat map of `rows × cols` values in [0, 1] (white → dark blue), each cell `cell` pixels.
pub fn heatmap(values: &[Vec<f32>], cell: usize) -> crate::Result<Vec<u8>> {
    let rows = values.len();
    let cols = values.iter().map(Vec::len).max().unwrap_or(0);
    let mut pm = canvas((cols * cell + 2) as u32, (rows * cell + 2) as u32)?;
    for (r, row) in values.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            let v = v.clamp(0.0, 1.0);
            let mix = |a: f32, b: f32| (a + (b - a) * v).round() as u8;
            rect(
                &mut pm,
                (1 + c * cell) as f32,
                (1 + r * cell) as f32,
                cell as f32 - 1.0,
                cell as f32 - 1.0,
                [mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0)],
            );
        }
    }
    png(&pm)
}
