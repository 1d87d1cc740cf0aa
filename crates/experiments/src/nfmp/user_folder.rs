//! A demonstration folder of the kind a user brings (issue 20), built without the benchmark
//! generators (no renderer, no robot model): 64×64 top-down scenes with a red disc whose centre
//! (u, v) varies and a fixed grey bar, and 7-joint, 100-step trajectories that depend smoothly
//! but non-linearly on the disc's position.
//!
//! Scene: background (0.80, 0.78, 0.70); a grey bar (0.35, 0.35, 0.40) over rows 52–57, columns
//! 8–55; a red disc (0.85, 0.20, 0.15) of radius 7 px centred at column 16 + 32·a', row
//! 14 + 28·b' (a', b' ∈ [0, 1] the disc position scaled from its range); pixel colours are the
//! area coverage of 4 × 4 sub-samples, so the image changes smoothly with (u, v).
//!
//! Trajectory, with a = 2a' − 1, b = 2b' − 1 ∈ [−1, 1], s(t) the minimum-jerk profile and
//! h(t) = sin(πt) a bump that is zero at both ends:
//!
//! q_j(t) = c_j + s(t)·(0.6·sin(1.5a + 0.5b)·α_j + 0.5·a·cos(1.2b)·β_j + 0.4·(a² − b²)·γ_j)
//!               + 0.5·h(t)·sin(πab/1.5 + a)·δ_j
//!
//! with c_j = 0.3·(j − 3) and α_j = cos(j), β_j = sin(1.3j + 0.4), γ_j = cos(0.7j + 1.1),
//! δ_j = sin(0.9j + 2.0) for joints j = 0…6; t ∈ [0, 1] at 100 uniform steps, radians.
//! Deterministic: no random draws.

use std::path::Path;

use nfmp::{Demonstration, SceneImage, Trajectory};

/// Image side (pixels).
pub const SIZE: usize = 64;
/// Trajectory steps.
pub const STEPS: usize = 100;
/// Joints.
pub const DOF: usize = 7;

/// The disc position (a', b') ∈ [0, 1]² of grid point `(i, k)` of an `n`-per-axis grid.
fn grid(n: usize) -> Vec<[f64; 2]> {
    let f = |i: usize| {
        if n == 1 {
            0.5
        } else {
            i as f64 / (n - 1) as f64
        }
    };
    (0..n)
        .flat_map(|i| (0..n).map(move |k| [f(i), f(k)]))
        .collect()
}

/// The scene of disc position `p` = (a', b') ∈ [0, 1]².
pub fn scene(p: [f64; 2]) -> SceneImage {
    let bg = [0.80, 0.78, 0.70];
    let bar = [0.35, 0.35, 0.40];
    let disc = [0.85, 0.20, 0.15];
    let (cx, cy, r) = (16.0 + 32.0 * p[0], 14.0 + 28.0 * p[1], 7.0);
    let mut rgb = Vec::with_capacity(SIZE * SIZE * 3);
    const SUB: usize = 4;
    for row in 0..SIZE {
        for col in 0..SIZE {
            let mut acc = [0.0f64; 3];
            for sr in 0..SUB {
                for sc in 0..SUB {
                    let y = row as f64 + (sr as f64 + 0.5) / SUB as f64;
                    let x = col as f64 + (sc as f64 + 0.5) / SUB as f64;
                    let c = if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                        disc
                    } else if (52.0..58.0).contains(&y) && (8.0..56.0).contains(&x) {
                        bar
                    } else {
                        bg
                    };
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                }
            }
            for a in acc {
                rgb.push((a / (SUB * SUB) as f64 * 255.0).round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    SceneImage::new(SIZE, SIZE, rgb).unwrap_or_else(|e| panic!("a {SIZE}x{SIZE} image: {e}"))
}

/// Minimum-jerk profile on [0, 1].
fn min_jerk(t: f64) -> f64 {
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Joint values (rad) at time `t` ∈ [0, 1] for disc position `p` = (a', b') ∈ [0, 1]².
pub fn joints(p: [f64; 2], t: f64) -> [f64; DOF] {
    let (a, b) = (2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0);
    let s = min_jerk(t);
    let h = (std::f64::consts::PI * t).sin();
    let g1 = 0.6 * (1.5 * a + 0.5 * b).sin();
    let g2 = 0.5 * a * (1.2 * b).cos();
    let g3 = 0.4 * (a * a - b * b);
    let g4 = 0.5 * (std::f64::consts::PI * a * b / 1.5 + a).sin();
    let mut q = [0.0; DOF];
    for (j, v) in q.iter_mut().enumerate() {
        let jf = j as f64;
        *v = 0.3 * (jf - 3.0)
            + s * (g1 * jf.cos() + g2 * (1.3 * jf + 0.4).sin() + g3 * (0.7 * jf + 1.1).cos())
            + h * g4 * (0.9 * jf + 2.0).sin();
    }
    q
}

/// The 100-step trajectory of disc position `p`.
pub fn trajectory(p: [f64; 2]) -> Trajectory {
    let t: Vec<f64> = (0..STEPS).map(|i| i as f64 / (STEPS - 1) as f64).collect();
    let q: Vec<f64> = t.iter().flat_map(|&t| joints(p, t)).collect();
    Trajectory::new(t, q, DOF).unwrap_or_else(|e| panic!("a {STEPS}-step trajectory: {e}"))
}

/// The demonstrations of an `n` × `n` grid of disc positions over the whole range, first axis
/// (column) slowest; task parameters (a', b') in `params.csv` for the baselines.
pub fn demos(n: usize) -> Vec<Demonstration> {
    grid(n)
        .into_iter()
        .enumerate()
        .map(|(i, p)| Demonstration {
            name: format!("demo_{i:03}"),
            scene: scene(p),
            trajectory: trajectory(p),
            task_params: Some(p.to_vec()),
        })
        .collect()
}

/// Writes `dir/train_3x3` (9 demonstrations) and `dir/test_4x4` (16, the same range) in the
/// demonstration-folder format of `nfmp::read_demos`.
pub fn write(dir: &Path) -> nfmp::Result<()> {
    nfmp::write_demos(&dir.join("train_3x3"), &demos(3))?;
    nfmp::write_demos(&dir.join("test_4x4"), &demos(4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectories_start_together_and_depend_non_linearly_on_the_disc() {
        // At t = 0 every trajectory is at c_j (s = h = 0).
        let q0 = joints([0.3, 0.9], 0.0);
        for (j, v) in q0.iter().enumerate() {
            assert!((v - 0.3 * (j as f64 - 3.0)).abs() < 1e-12);
        }
        // Midpoint in parameters is not the midpoint of the end values (g3 = a² − b²).
        let e = |p| joints(p, 1.0);
        let (l, r, m) = (e([0.0, 0.5]), e([1.0, 0.5]), e([0.5, 0.5]));
        let gap: f64 = (0..DOF)
            .map(|j| (m[j] - (l[j] + r[j]) / 2.0).abs())
            .fold(0.0, f64::max);
        assert!(gap > 0.1, "{gap}");
    }

    #[test]
    fn the_disc_moves_in_the_image() {
        let a = scene([0.0, 0.0]);
        let b = scene([1.0, 1.0]);
        // Pixel (row 14, col 16) is the disc centre of the first scene only.
        let px = |s: &SceneImage| s.rgb()[(14 * SIZE + 16) * 3];
        assert_eq!(px(&a), (0.85f64 * 255.0).round() as u8);
        assert_eq!(px(&b), (0.80f64 * 255.0).round() as u8);
    }
}
