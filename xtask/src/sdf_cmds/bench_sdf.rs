//! `cargo xtask bench sdf`: signed-distance queries per second on a ≈ 10 k-triangle mesh,
//! 100 k points, 2 threads; JSON lines to `target/bench/sdf.json`.
//!
//! The peer figure is quoted from `docs/performance.md` (pysdf robust, the fastest peer measured
//! earlier on this kind of machine); it is not re-run here.

use std::time::Instant;

use anyhow::Context;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdf_data::{MeshSdf, TriangleMesh, WatertightMesh};

use crate::util::{git_commit, workspace_root, write_atomic};

/// Fastest peer in `docs/performance.md`: pysdf (robust), upper end of its 0.42–0.60 M points/s.
const PEER_POINTS_PER_S: f64 = 0.6e6;
const PEER_NAME: &str = "pysdf robust";
const N_POINTS: usize = 100_000;
const THREADS: usize = 2;
const REPEATS: usize = 7;

/// Closest distance over all triangles (independent check of the BVH on a subset).
fn brute_force(mesh: &TriangleMesh, p: &Point3<f64>) -> f64 {
    let mut best = f64::INFINITY;
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(f);
        let n = (b - a).cross(&(c - a));
        if n.norm() > 0.0 {
            let n = n.normalize();
            let q = p - n * n.dot(&(p - a));
            if [(a, b), (b, c), (c, a)]
                .iter()
                .all(|(s, e)| (e - s).cross(&(q - s)).dot(&n) >= 0.0)
            {
                best = best.min((p - q).norm());
            }
        }
        for (s, e) in [(a, b), (b, c), (c, a)] {
            let t = ((p - s).dot(&(e - s)) / (e - s).norm_squared()).clamp(0.0, 1.0);
            best = best.min((p - (s + (e - s) * t)).norm());
        }
    }
    best
}

/// CPU seconds (user + system) used so far by this process, from `/proc/self/stat` (Linux).
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(ticks / 100.0)
}

/// The 1-minute load average, to say how busy the shared machine was.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

struct Case {
    name: &'static str,
    sdf: MeshSdf,
}

pub fn run() -> anyhow::Result<()> {
    // Torus 100 × 50 quads = 10 000 triangles; query box = bounding box grown by 20 %.
    let mesh = TriangleMesh::torus(1.0, 0.3, 100, 50);
    let watertight = WatertightMesh::new(mesh.clone()).context("bench torus")?;
    let (lo, hi) = mesh.bounding_box().context("empty bench mesh")?;
    let centre = nalgebra::center(&lo, &hi);
    let half = (hi - lo) * 0.6;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let points: Vec<Point3<f64>> = (0..N_POINTS)
        .map(|_| centre + Vector3::from_fn(|k, _| rng.random_range(-half[k]..half[k])))
        .collect();
    let cases = [
        Case {
            name: "torus-10k-pseudonormal",
            sdf: MeshSdf::new(&watertight),
        },
        Case {
            name: "torus-10k-winding-number",
            sdf: MeshSdf::with_winding_number(&mesh)?,
        },
    ];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(THREADS)
        .build()
        .context("building the rayon pool")?;
    let commit = git_commit();
    let mut lines = String::new();
    println!(
        "bench sdf: {} triangles, {N_POINTS} points, {THREADS} threads, median of {REPEATS}",
        mesh.faces.len()
    );
    for case in &cases {
        let mut times = Vec::with_capacity(REPEATS);
        let mut result = Vec::new();
        let cpu_start = process_cpu_s();
        for _ in 0..REPEATS {
            let t = Instant::now();
            result = pool.install(|| case.sdf.signed_distances(&points));
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        // Points per CPU-second of the whole process over all repeats: on a shared, loaded machine
        // the wall-clock figure undercounts; this one says what the code does per core.
        let points_per_cpu_s = match (cpu_start, process_cpu_s()) {
            (Some(a), Some(b)) if b > a => Some((REPEATS * N_POINTS) as f64 / (b - a)),
            _ => None,
        };
        let load = load_average();
        // Accuracy on a subset: |sdf| against brute force, sign against the other rule.
        let max_err = points
            .iter()
            .zip(&result)
            .step_by(N_POINTS / 500)
            .map(|(p, d)| (d.abs() - brute_force(&mesh, p)).abs())
            .fold(0.0, f64::max);
        let sign_disagree = points
            .iter()
            .zip(&result)
            .step_by(N_POINTS / 2000)
            .filter(|(p, d)| {
                let other = cases[0].sdf.signed_distance(p).min(f64::MAX);
                (other < 0.0) != (**d < 0.0) && d.abs() > 1e-9
            })
            .count();
        times.sort_by(f64::total_cmp);
        let median = times[REPEATS / 2];
        let min = times[0];
        let pps = N_POINTS as f64 / (median / 1e3);
        println!(
            "  {:<26} median {median:8.2} ms  min {min:8.2} ms  {:6.3} M points/s  = {:.2}× {PEER_NAME} (≈ {:.2} M/s, quoted from docs/performance.md, not re-run)  max |d| error vs brute force on 500 points {max_err:.1e}, sign disagreements vs pseudo-normal on 2000 points {sign_disagree}",
            case.name,
            pps / 1e6,
            pps / PEER_POINTS_PER_S,
            PEER_POINTS_PER_S / 1e6,
        );
        if let Some(c) = points_per_cpu_s {
            println!(
                "  {:<26} {:.3} M points per CPU-second (× {THREADS} threads = {:.3} M/s if both cores were free: an extrapolation, not a measurement); 1-min load average {}",
                "",
                c / 1e6,
                c * THREADS as f64 / 1e6,
                load.map_or("unknown".to_string(), |l| format!("{l:.2}")),
            );
        }
        let line = serde_json::json!({
            "case": case.name,
            "points_per_s": pps,
            "median_ms": median,
            "min_ms": min,
            "threads": THREADS,
            "commit": commit,
            "triangles": mesh.faces.len(),
            "points": N_POINTS,
            "ratio_vs_peer": pps / PEER_POINTS_PER_S,
            "peer": format!("{PEER_NAME} {PEER_POINTS_PER_S} points/s (docs/performance.md, not re-run)"),
            "max_abs_error_vs_brute_force": max_err,
            "points_per_cpu_s": points_per_cpu_s,
            "load_average_1min": load,
        });
        lines.push_str(&line.to_string());
        lines.push('\n');
    }
    let out = workspace_root().join("target/bench/sdf.json");
    write_atomic(&out, lines.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
