//! `cargo xtask sdf`: signed distances of the user's points to the user's mesh.
//!
//! Points in: CSV (`x,y,z` per line; a non-numeric first line is taken as a header; `#` comments)
//! or `.npy` (`float32`/`float64`, shape `(n, 3)`, C order; read by `sdf_data::read_npy_points`).
//! A closed mesh whose faces point inward is flipped (and the command says so).
//! Out: CSV `x,y,z,sdf` with a header line, or `.npy` `float64` shape `(n, 4)` (columns x, y, z, sdf).
//! Distances are in the mesh's units, negative inside.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};
use nalgebra::Point3;
use npyz::WriterBuilder;
use sdf_data::{MeshSdf, SignRule, WatertightMesh, edge_defects, read_mesh};

use super::SdfArgs;
use crate::util::{Output, check_outputs, write_atomic};

fn is_npy(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
}

fn is_csv(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv") || e.eq_ignore_ascii_case("txt"))
}

/// Reads `(n, 3)` points from CSV or `.npy`.
fn read_points(path: &Path) -> anyhow::Result<Vec<Point3<f64>>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading points `{}`", path.display()))?;
    let points = if is_npy(path) {
        // The bounded reader of sdf-data: shape, dtype and order checked against the file's
        // length before anything is allocated.
        sdf_data::read_npy_points(&bytes, path)?
    } else if is_csv(path) {
        let text = std::str::from_utf8(&bytes)
            .with_context(|| format!("`{}` is not utf-8 text", path.display()))?;
        let mut pts = Vec::new();
        let mut first_data_line = true;
        for (l, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let fields: Vec<&str> = line
                .split([',', ';', ' ', '\t'])
                .filter(|s| !s.is_empty())
                .collect();
            let parsed: Result<Vec<f64>, _> = fields.iter().map(|s| s.parse::<f64>()).collect();
            match parsed {
                Ok(v) if v.len() == 3 => pts.push(Point3::new(v[0], v[1], v[2])),
                Ok(v) => bail!(
                    "`{}` line {}: {} values, expected 3 (x,y,z)",
                    path.display(),
                    l + 1,
                    v.len()
                ),
                Err(_) if first_data_line => {} // header
                Err(e) => bail!(
                    "`{}` line {}: malformed number ({e}): `{line}`",
                    path.display(),
                    l + 1
                ),
            }
            first_data_line = false;
        }
        pts
    } else {
        bail!(
            "points file `{}`: unknown extension (expected .csv, .txt or .npy)",
            path.display()
        );
    };
    if points.is_empty() {
        bail!("`{}` contains no points", path.display());
    }
    if let Some((i, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| !p.coords.iter().all(|c| c.is_finite()))
    {
        bail!("`{}`: point {i} is not finite: {p:?}", path.display());
    }
    Ok(points)
}

fn write_output(path: &Path, points: &[Point3<f64>], sdf: &[f64]) -> anyhow::Result<()> {
    let bytes = if is_npy(path) {
        let mut buf = Vec::new();
        {
            let mut w = npyz::WriteOptions::new()
                .default_dtype()
                .shape(&[points.len() as u64, 4])
                .writer(&mut buf)
                .begin_nd()?;
            for (p, d) in points.iter().zip(sdf) {
                for v in [p.x, p.y, p.z, *d] {
                    w.push(&v)?;
                }
            }
            w.finish()?;
        }
        buf
    } else if is_csv(path) {
        let mut s = String::with_capacity(points.len() * 80);
        s.push_str("x,y,z,sdf\n");
        for (p, d) in points.iter().zip(sdf) {
            s.push_str(&format!("{:?},{:?},{:?},{:?}\n", p.x, p.y, p.z, d));
        }
        s.into_bytes()
    } else {
        bail!(
            "output `{}`: unknown extension (expected .csv, .txt or .npy)",
            path.display()
        );
    };
    write_atomic(path, &bytes)
}

pub fn run(args: SdfArgs) -> anyhow::Result<()> {
    check_outputs(&[&args.mesh, &args.points], &[Output::File(&args.out)])?;
    if !(is_npy(&args.out) || is_csv(&args.out)) {
        bail!(
            "output `{}`: unknown extension (expected .csv, .txt or .npy)",
            args.out.display()
        );
    }
    let mesh = read_mesh(&args.mesh).with_context(|| "reading the mesh")?;
    let (nv, nf) = (mesh.vertices.len(), mesh.faces.len());
    let defects = edge_defects(&mesh);
    let sdf = match WatertightMesh::new_outward(mesh.clone()) {
        Ok((w, flipped)) => {
            if flipped {
                eprintln!(
                    "mesh faces are oriented inward (negative enclosed volume): flipped them, so inside is negative"
                );
            }
            if args.winding_number {
                // The winding-number sign rule uses |w| > ½: either orientation gives the same signs.
                MeshSdf::with_winding_number(&mesh)?
            } else {
                MeshSdf::new(&w)
            }
        }
        Err(e) => {
            eprintln!(
                "mesh is not watertight ({e}; {} boundary, {} non-manifold, {} inconsistently oriented edges, {} degenerate faces): signs from the generalised winding number",
                defects.boundary,
                defects.non_manifold,
                defects.inconsistent,
                defects.degenerate_faces
            );
            MeshSdf::with_winding_number(&mesh)?
        }
    };
    println!(
        "read mesh `{}`: {nv} vertices, {nf} faces; sign rule: {}",
        args.mesh.display(),
        match sdf.sign_rule() {
            SignRule::PseudoNormal => "pseudo-normal (watertight)",
            SignRule::WindingNumber => "generalised winding number",
        }
    );
    let points = read_points(&args.points)?;
    println!(
        "read {} points from `{}`",
        points.len(),
        args.points.display()
    );
    let t = Instant::now();
    let d = sdf.signed_distances(&points);
    let secs = t.elapsed().as_secs_f64();
    let inside = d.iter().filter(|v| **v < 0.0).count();
    let (lo, hi) = d
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    write_output(&args.out, &points, &d)?;
    println!(
        "wrote {} signed distances to `{}` (min {lo:.6}, max {hi:.6}, {inside} inside; {:.3} s, {:.0} points/s)",
        d.len(),
        args.out.display(),
        secs,
        d.len() as f64 / secs.max(1e-12)
    );
    Ok(())
}
