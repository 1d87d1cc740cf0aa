//! `cargo xtask sdf`: signed distances of the user's points to the user's mesh.
//!
//! Points in: CSV (`x,y,z` per line, through `nf_io::table` and the `csv` crate; an optional
//! header line of names; `#` comments), `.txt` (sdf-data's XYZ text: `x y z` or `x,y,z` per line)
//! or `.npy` (`float32`/`float64`, shape `(n, 3)`, C order; read by `sdf_data::read_npy_points`).
//! A closed mesh whose faces point inward is flipped (and the command says so).
//! Out: CSV `x,y,z,sdf` with a header line (`.csv` or `.txt`, through the `csv` crate), or `.npy` `float64` shape `(n, 4)` (columns x, y, z, sdf).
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

fn is_txt(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("txt"))
}

/// `.csv`, or `.txt` (read as XYZ text, written as CSV).
fn is_csv(path: &Path) -> bool {
    is_txt(path)
        || path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Reads `(n, 3)` points from CSV or `.npy`.
fn read_points(path: &Path) -> anyhow::Result<Vec<Point3<f64>>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading points `{}`", path.display()))?;
    let points = if is_npy(path) {
        // The bounded reader of sdf-data: shape, dtype and order checked against the file's
        // length before anything is allocated.
        sdf_data::read_npy_points(&bytes, path)?
    } else if is_txt(path) {
        // Whitespace- or comma-separated `x y z` (or `x y z nx ny nz`): sdf-data's XYZ reader.
        sdf_data::read_cloud(path)?.points
    } else if is_csv(path) {
        let table = nf_io::table::parse_table(&bytes, path)?;
        if let Some(names) = &table.names
            && names.len() != 3
        {
            bail!(
                "`{}`: header {names:?} has {} columns, expected 3 (x,y,z)",
                path.display(),
                names.len()
            );
        }
        if let Some(row) = table.rows.first()
            && row.len() != 3
        {
            bail!(
                "`{}`: {} values per row, expected 3 (x,y,z)",
                path.display(),
                row.len()
            );
        }
        table
            .rows
            .iter()
            .map(|r| Point3::new(r[0], r[1], r[2]))
            .collect()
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
        let rows: Vec<Vec<f64>> = points
            .iter()
            .zip(sdf)
            .map(|(p, d)| vec![p.x, p.y, p.z, *d])
            .collect();
        nf_io::table::table_bytes(path, Some(&["x", "y", "z", "sdf"]), &rows)?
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
