//! The two simulated NFMP benchmarks: scenes (boxes on a table under a fixed camera) and
//! Cartesian via-point paths with minimum-jerk timing, 100 steps.
//!
//! World frame: the robot base at the origin on the table top (z = 0), x forward, z up; metres.
//! The tool point is the Panda's `panda_hand_tcp` (between the fingertips), pointing straight down
//! with the orientation of the start pose; the start is the tool point of the Panda's ready configuration
//! q = (0, −π/4, 0, −3π/4, 0, π/2, π/4).
//!
//! 1. **Reach-into-hole** (official Sim 1 analogue): 2 hidden parameters, the hole position (x, y) on the table.
//!    A blue board `0.14 × 0.14 × 0.06` m centred on (x, y) with a dark `0.05` m square hole on top.
//!    Path: start → (x, y, 0.21) above the hole → (x, y, 0.04) 2 cm into the hole.
//! 2. **Between-walls** (official Sim 2 analogue): 3 hidden parameters, the heights h1, h2 of two walls
//!    and the x of the container. Walls span x ∈ [0.30, 0.70], 0.03 m thick, centred at y = +0.10 (green, h1)
//!    and y = −0.10 (orange, h2); a red container `0.12 × 0.12 × 0.08` at (x_c, −0.30); a yellow cube at (0.45, 0.25).
//!    Path: start → above the cube (0.45, 0.25, 0.10) → over wall 1 (0.45, 0.10, h1 + 0.06)
//!    → over wall 2 ((0.45 + x_c)/2, −0.10, h2 + 0.06) → above the container (x_c, −0.30, 0.14).
//! 3. **Around-obstacle** (issue 15 item 6: not affine in its parameters): 2 hidden parameters, the
//!    position (x_o, y_o) of a purple pillar `0.07 × 0.07 × 0.18` m; a fixed green goal pad
//!    `0.08 × 0.08 × 0.01` at (0.42, −0.36). Path: start → a via point on a circle of radius 0.13 m
//!    around the pillar, (x_o + 0.13·cos φ, y_o + 0.13·sin φ, z_v), → above the pad (0.42, −0.36, 0.10),
//!    where the angle φ = π/2 + 1.3·y_o/0.15 + 0.6·(x_o − 0.5)/0.1 turns the passing side with the
//!    pillar's position and the height z_v = 0.14 + 0.12·((x_o − 0.5)/0.1)² rises towards both
//!    ends of the x range; so the via point is a trigonometric (and the height a quadratic)
//!    function of the parameters.
//!
//! Timing: each segment between consecutive via points follows the minimum-jerk profile
//! s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (Flash & Hogan 1985), with a duration proportional to its length;
//! the whole path is sampled at 100 uniform times t ∈ [0, 1].

use nalgebra::Vector3;

use super::render::{AaBox, Camera, Shading};

/// Which benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Task {
    /// 2 parameters: hole (x, y).
    ReachIntoHole,
    /// 3 parameters: wall heights h1, h2 and container x.
    BetweenWalls,
    /// 2 parameters: pillar (x, y); the via point around it is non-linear in them.
    AroundObstacle,
}

/// Number of trajectory steps.
pub const STEPS: usize = 100;

impl Task {
    /// Every benchmark, in report order.
    pub const ALL: [Task; 3] = [
        Task::ReachIntoHole,
        Task::BetweenWalls,
        Task::AroundObstacle,
    ];

    /// Folder name of the task.
    pub fn name(self) -> &'static str {
        match self {
            Task::ReachIntoHole => "reach_into_hole",
            Task::BetweenWalls => "between_walls",
            Task::AroundObstacle => "around_obstacle",
        }
    }

    /// Parameter names, units m.
    pub fn param_names(self) -> &'static [&'static str] {
        match self {
            Task::ReachIntoHole => &["hole_x", "hole_y"],
            Task::BetweenWalls => &["wall1_height", "wall2_height", "container_x"],
            Task::AroundObstacle => &["pillar_x", "pillar_y"],
        }
    }

    /// (min, max) of each parameter (m); train and test grids span the same ranges.
    pub fn ranges(self) -> &'static [(f64, f64)] {
        match self {
            Task::ReachIntoHole => &[(0.40, 0.60), (-0.20, 0.20)],
            Task::BetweenWalls => &[(0.10, 0.25), (0.10, 0.25), (0.35, 0.60)],
            Task::AroundObstacle => &[(0.40, 0.60), (-0.15, 0.15)],
        }
    }

    /// Training grid size per axis (3) and the test grid sizes (4, 5).
    pub fn grids(self) -> (usize, [usize; 2]) {
        (3, [4, 5])
    }

    /// All parameter vectors of an n-per-axis grid, the first parameter varying slowest.
    pub fn grid(self, n: usize) -> Vec<Vec<f64>> {
        let ranges = self.ranges();
        let axis = |k: usize, i: usize| {
            let (lo, hi) = ranges[k];
            if n == 1 {
                (lo + hi) / 2.0
            } else {
                lo + (hi - lo) * i as f64 / (n - 1) as f64
            }
        };
        let dims = ranges.len();
        let total = n.pow(dims as u32);
        (0..total)
            .map(|mut idx| {
                let mut p = vec![0.0; dims];
                for k in (0..dims).rev() {
                    p[k] = axis(k, idx % n);
                    idx /= n;
                }
                p
            })
            .collect()
    }

    /// Indices (into [`Task::grid`]) of the grid's corner scenes.
    pub fn corner_indices(self, n: usize) -> Vec<usize> {
        let dims = self.ranges().len();
        (0..(1usize << dims))
            .map(|bits| {
                (0..dims).fold(0, |acc, k| {
                    acc * n
                        + if bits >> (dims - 1 - k) & 1 == 1 {
                            n - 1
                        } else {
                            0
                        }
                })
            })
            .collect()
    }

    /// The order in which the data-efficiency subsets of the n-per-axis training grid take its
    /// scenes (issue 15 item 5): the corners ([`Task::corner_indices`]) first, then the other
    /// scenes by their squared distance from the grid's centre in grid steps (exact integers),
    /// ties broken by a random key per scene drawn from `rng`. A subset of k scenes is the first
    /// k of this order, so one seed's subsets are nested (corners ⊂ middle ⊂ all).
    /// On the 3 × 3 grid: the 4 corners, the centre, then the 4 edge midpoints in random order;
    /// on the 3 × 3 × 3 grid: the 8 corners, the centre, the 6 face centres, then the 12 edge
    /// midpoints.
    pub fn curve_order(self, n: usize, rng: &mut impl rand::Rng) -> Vec<usize> {
        let dims = self.ranges().len();
        let corners = self.corner_indices(n);
        let centre_d2 = |mut idx: usize| -> usize {
            let mut d2 = 0;
            for _ in 0..dims {
                // Twice the offset from the centre, so that it stays an integer for even n.
                let twice = (2 * (idx % n)).abs_diff(n - 1);
                d2 += twice * twice;
                idx /= n;
            }
            d2
        };
        // One key per scene in grid order, drawn whether or not the scene is a corner, so the
        // draws do not depend on the corners.
        let keys: Vec<u64> = (0..n.pow(dims as u32)).map(|_| rng.random()).collect();
        let mut rest: Vec<usize> = (0..keys.len()).filter(|i| !corners.contains(i)).collect();
        rest.sort_by_key(|&i| (centre_d2(i), keys[i]));
        corners.into_iter().chain(rest).collect()
    }

    /// The size of the middle data-efficiency subset of the n-per-axis grid: the geometric mean
    /// of the corner count and the grid's scene count, rounded down (6 of 9 on the 3 × 3 grid,
    /// 14 of 27 on the 3 × 3 × 3 grid), so the curve's three points are about evenly spaced on a
    /// log scale.
    pub fn middle_size(self, n: usize) -> usize {
        let dims = self.ranges().len() as u32;
        let product = (1usize << dims) * n.pow(dims);
        (0..=product)
            .take_while(|m| m * m <= product)
            .last()
            .unwrap_or(0)
    }

    /// Indices (into [`Task::grid`], ascending) of the middle data-efficiency subset: the first
    /// [`Task::middle_size`] scenes of [`Task::curve_order`].
    pub fn middle_indices(self, n: usize, rng: &mut impl rand::Rng) -> Vec<usize> {
        let mut idx = self.curve_order(n, rng);
        idx.truncate(self.middle_size(n));
        idx.sort_unstable();
        idx
    }

    /// The boxes of the scene with parameters `p`.
    pub fn scene(self, p: &[f64]) -> Vec<AaBox> {
        let mut boxes = table_and_base().to_vec();
        match self {
            Task::ReachIntoHole => {
                let (x, y) = (p[0], p[1]);
                boxes.push(AaBox {
                    min: [x - 0.07, y - 0.07, 0.0],
                    max: [x + 0.07, y + 0.07, 0.06],
                    rgb: [0.25, 0.40, 0.75],
                });
                boxes.push(AaBox {
                    min: [x - 0.025, y - 0.025, 0.06],
                    max: [x + 0.025, y + 0.025, 0.062],
                    rgb: [0.12, 0.12, 0.15],
                });
            }
            Task::BetweenWalls => {
                let (h1, h2, xc) = (p[0], p[1], p[2]);
                boxes.push(AaBox {
                    min: [0.30, 0.085, 0.0],
                    max: [0.70, 0.115, h1],
                    rgb: [0.30, 0.65, 0.35],
                });
                boxes.push(AaBox {
                    min: [0.30, -0.115, 0.0],
                    max: [0.70, -0.085, h2],
                    rgb: [0.85, 0.55, 0.25],
                });
                boxes.push(AaBox {
                    min: [xc - 0.06, -0.36, 0.0],
                    max: [xc + 0.06, -0.24, 0.08],
                    rgb: [0.75, 0.25, 0.25],
                });
                boxes.push(AaBox {
                    min: [xc - 0.045, -0.345, 0.08],
                    max: [xc + 0.045, -0.255, 0.082],
                    rgb: [0.30, 0.12, 0.12],
                });
                boxes.push(AaBox {
                    min: [0.43, 0.23, 0.0],
                    max: [0.47, 0.27, 0.04],
                    rgb: [0.85, 0.80, 0.30],
                });
            }
            Task::AroundObstacle => {
                let (x, y) = (p[0], p[1]);
                boxes.push(AaBox {
                    min: [x - 0.035, y - 0.035, 0.0],
                    max: [x + 0.035, y + 0.035, 0.18],
                    rgb: [0.55, 0.30, 0.70],
                });
                boxes.push(AaBox {
                    min: [0.38, -0.40, 0.0],
                    max: [0.46, -0.32, 0.01],
                    rgb: [0.30, 0.70, 0.35],
                });
            }
        }
        boxes
    }

    /// The via points after the start point (m, world frame).
    pub fn via_points(self, p: &[f64]) -> Vec<Vector3<f64>> {
        match self {
            Task::ReachIntoHole => vec![
                Vector3::new(p[0], p[1], 0.21),
                Vector3::new(p[0], p[1], 0.04),
            ],
            Task::BetweenWalls => vec![
                Vector3::new(0.45, 0.25, 0.10),
                Vector3::new(0.45, 0.10, p[0] + 0.06),
                Vector3::new((0.45 + p[2]) / 2.0, -0.10, p[1] + 0.06),
                Vector3::new(p[2], -0.30, 0.14),
            ],
            Task::AroundObstacle => {
                let (x, y) = (p[0], p[1]);
                let u = (x - 0.5) / 0.1;
                let phi = std::f64::consts::FRAC_PI_2 + 1.3 * y / 0.15 + 0.6 * u;
                vec![
                    Vector3::new(
                        x + 0.13 * phi.cos(),
                        y + 0.13 * phi.sin(),
                        0.14 + 0.12 * u * u,
                    ),
                    Vector3::new(0.42, -0.36, 0.10),
                ]
            }
        }
    }
}

/// The boxes every benchmark scene has: the table top and the robot's base.
pub fn table_and_base() -> [AaBox; 2] {
    [
        AaBox {
            min: [-0.30, -0.70, -0.05],
            max: [1.00, 0.70, 0.0],
            rgb: [0.72, 0.62, 0.50],
        },
        AaBox {
            min: [-0.10, -0.10, 0.0],
            max: [0.10, 0.10, 0.12],
            rgb: [0.45, 0.45, 0.48],
        },
    ]
}

/// The fixed camera of both benchmarks: a three-quarter view of the table from the front right.
pub fn camera() -> Camera {
    Camera {
        eye: [1.30, -0.90, 1.00],
        target: [0.45, -0.02, 0.05],
        fov_y_deg: 30.0,
    }
}

/// Lighting of both benchmarks.
pub fn shading() -> Shading {
    Shading {
        light_dir: [0.4, -0.3, 1.0],
        ambient: 0.45,
        background: [0.55, 0.65, 0.78],
        supersample: 3,
    }
}

/// Minimum-jerk position profile on τ ∈ [0, 1].
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// `steps` positions through `points` (start first) at uniform times in [0, 1]: one minimum-jerk segment
/// between consecutive points, segment durations proportional to their lengths.
pub fn min_jerk_path(points: &[Vector3<f64>], steps: usize) -> Vec<Vector3<f64>> {
    let lens: Vec<f64> = points
        .windows(2)
        .map(|w| (w[1] - w[0]).norm().max(1e-6))
        .collect();
    let total: f64 = lens.iter().sum();
    let mut bounds = vec![0.0];
    for l in &lens {
        bounds.push(bounds.last().copied().unwrap_or(0.0) + l / total);
    }
    (0..steps)
        .map(|i| {
            let t = i as f64 / (steps - 1) as f64;
            let seg = (0..lens.len())
                .find(|&k| t <= bounds[k + 1])
                .unwrap_or(lens.len() - 1);
            let tau = (t - bounds[seg]) / (bounds[seg + 1] - bounds[seg]);
            points[seg] + (points[seg + 1] - points[seg]) * min_jerk(tau)
        })
        .collect()
}

/// The 100-step Cartesian tool path of scene `p`, starting at `start`.
pub fn cartesian_path(task: Task, p: &[f64], start: Vector3<f64>) -> Vec<Vector3<f64>> {
    let mut pts = vec![start];
    pts.extend(task.via_points(p));
    min_jerk_path(&pts, STEPS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_has_zero_velocity_and_acceleration_at_the_ends() {
        let h = 1e-4;
        for t in [0.0, 1.0] {
            let v = (min_jerk(t + h) - min_jerk(t - h)) / (2.0 * h);
            assert!(v.abs() < 1e-6, "{v}");
        }
        assert_eq!(min_jerk(0.5), 0.5);
        // Peak velocity of the min-jerk profile is 15/8 at τ = 1/2.
        let v = (min_jerk(0.5 + h) - min_jerk(0.5 - h)) / (2.0 * h);
        assert!((v - 1.875).abs() < 1e-6);
    }

    #[test]
    fn path_passes_through_via_points_and_ends_at_the_last() {
        let pts = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 3.0, 0.0),
        ];
        let path = min_jerk_path(&pts, 101);
        assert_eq!(path[0], pts[0]);
        assert!((path[100] - pts[2]).norm() < 1e-12);
        // The first segment is 1/4 of the length: at t = 0.25 the path is at the via point.
        assert!((path[25] - pts[1]).norm() < 1e-9);
    }

    /// Squared distance of grid scene `i` from the centre, in half grid steps, computed from the
    /// parameters (an independent route from `curve_order`'s index arithmetic).
    fn centre_distance(t: Task, n: usize, i: usize) -> f64 {
        let p = &t.grid(n)[i];
        t.ranges()
            .iter()
            .zip(p)
            .map(|(&(lo, hi), &v)| {
                let u = (v - lo) / (hi - lo) * (n - 1) as f64 * 2.0 - (n - 1) as f64;
                u * u
            })
            .sum()
    }

    #[test]
    fn the_middle_subsets_hold_the_corners_and_the_scenes_nearest_the_centre() {
        use rand::SeedableRng;
        for (t, size, all) in [(Task::ReachIntoHole, 6, 9), (Task::BetweenWalls, 14, 27)] {
            assert_eq!(t.middle_size(3), size, "{t:?}");
            let mut seen = std::collections::BTreeSet::new();
            for seed in 0..20 {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let order = t.curve_order(3, &mut rng);
                let mut sorted = order.clone();
                sorted.sort_unstable();
                assert_eq!(sorted, (0..all).collect::<Vec<_>>(), "a permutation");
                let corners = t.corner_indices(3);
                assert_eq!(order[..corners.len()], corners[..]);
                // After the corners, the distance from the centre never decreases, the centre
                // (index all/2) first.
                assert_eq!(order[corners.len()], all / 2);
                for w in order[corners.len()..].windows(2) {
                    assert!(
                        centre_distance(t, 3, w[0]) <= centre_distance(t, 3, w[1]) + 1e-9,
                        "{t:?} {order:?}"
                    );
                }
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let middle = t.middle_indices(3, &mut rng);
                assert_eq!(middle.len(), size);
                assert!(middle.windows(2).all(|w| w[0] < w[1]), "ascending, unique");
                assert!(corners.iter().all(|c| middle.contains(c)));
                let mut again = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                assert_eq!(t.middle_indices(3, &mut again), middle, "deterministic");
                seen.insert(middle);
            }
            // The last scene of the middle subset is a tie (4 edge midpoints on 3 × 3, 6 face
            // centres on 3 × 3 × 3, of which 5 are taken): the seed must break it differently.
            assert!(seen.len() > 1, "{t:?}: the same subset for 20 seeds");
        }
        // 3 × 3 × 3: the middle subset is the corners, the centre and 5 of the 6 face centres.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let m = Task::BetweenWalls.middle_indices(3, &mut rng);
        let faces = m
            .iter()
            .filter(|&&i| centre_distance(Task::BetweenWalls, 3, i) == 4.0)
            .count();
        assert_eq!(faces, 5, "{m:?}");
    }

    #[test]
    fn grids_share_corners_and_5x5_contains_3x3() {
        let t = Task::ReachIntoHole;
        let g3 = t.grid(3);
        let g5 = t.grid(5);
        assert_eq!(g3.len(), 9);
        for p in &g3 {
            assert!(
                g5.iter()
                    .any(|q| (q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12)
            );
        }
        let c = Task::BetweenWalls.corner_indices(3);
        let g = Task::BetweenWalls.grid(3);
        assert_eq!(c.len(), 8);
        for i in c {
            for (k, &(lo, hi)) in Task::BetweenWalls.ranges().iter().enumerate() {
                assert!(g[i][k] == lo || g[i][k] == hi);
            }
        }
    }
}
