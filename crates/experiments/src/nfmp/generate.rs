//! Generates the two NFMP benchmarks as demonstration folders (the `nfmp` crate's format):
//! scenes rendered by [`super::render`], Cartesian paths from [`super::tasks`], joint trajectories
//! from `robot-io`'s damped-least-squares IK in continuity mode (each step seeded by the previous one,
//! the first by the Panda's ready configuration, whose tool pose is the path's start).
//!
//! Everything is deterministic: no random draws, so the same code gives the same bytes.

use std::path::Path;

use crate::error::Context;
use nalgebra::{Isometry3, Translation3, Vector3};
use nfmp::{Demonstration, SceneImage, Trajectory};
use robot_io::{Chain, IkConfig, PANDA_TCP_LINK, ik_path, panda_arm};

use super::render::render;
use super::tasks::{STEPS, Task, camera, cartesian_path, shading};

/// The Panda's ready configuration (rad), the start of every demonstration.
pub const Q_READY: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// The arm, its tool link and the start pose.
pub struct Generator {
    chain: Chain,
    link: usize,
    world_from_start: Isometry3<f64>,
}

/// One split of a task (train or a test grid).
pub struct Split {
    /// `train_3x3`, `test_4x4`, …
    pub name: String,
    /// Grid points per axis.
    pub n: usize,
    /// The demonstrations, in grid order.
    pub demos: Vec<Demonstration>,
}

/// The hidden task parameters of a generated demonstration; an error naming it where it has
/// none (a folder read without `params.csv`).
pub fn task_params(d: &Demonstration) -> crate::Result<&[f64]> {
    d.task_params
        .as_deref()
        .ok_or_else(|| crate::Error::MissingTaskParams {
            demo: d.name.clone(),
        })
}

impl Generator {
    /// The Panda arm (fingers open 0.04 m each), tool link `panda_hand_tcp`.
    pub fn new() -> crate::Result<Self> {
        let chain = panda_arm(0.04).context("building the panda arm")?;
        let link = chain
            .link_index(PANDA_TCP_LINK)
            .context("finding the panda tcp link")?;
        let world_from_start = chain.link_pose(&Q_READY, link)?;
        Ok(Self {
            chain,
            link,
            world_from_start,
        })
    }

    /// The tool position of the ready configuration (the start of every path).
    pub fn start(&self) -> Vector3<f64> {
        self.world_from_start.translation.vector
    }

    /// The 100-step joint trajectory of scene `p` (t uniform in [0, 1]).
    pub fn trajectory(&self, task: Task, p: &[f64]) -> crate::Result<Trajectory> {
        let path = cartesian_path(task, p, self.start());
        self.joint_path(&path)
            .with_context(|| format!("ik for {} scene {p:?}", task.name()))
    }

    /// The joint trajectory of the Cartesian tool path `path` (the start pose's orientation
    /// throughout, t uniform in [0, 1]); an error if the Panda cannot follow it continuously.
    pub fn joint_path(&self, path: &[Vector3<f64>]) -> crate::Result<Trajectory> {
        let targets: Vec<Isometry3<f64>> = path
            .iter()
            .map(|x| Isometry3::from_parts(Translation3::from(*x), self.world_from_start.rotation))
            .collect();
        self.pose_path(&targets)
    }

    /// The tool pose of the ready configuration (the start of every path).
    pub fn world_from_start(&self) -> Isometry3<f64> {
        self.world_from_start
    }

    /// The joint trajectory through the tool poses `targets` (t uniform in [0, 1]); an error if
    /// the Panda cannot follow them continuously.
    pub fn pose_path(&self, targets: &[Isometry3<f64>]) -> crate::Result<Trajectory> {
        let config = IkConfig {
            max_joint_jump: 0.3,
            ..IkConfig::default()
        };
        let qs = ik_path(&self.chain, self.link, targets, &Q_READY, &config)?;
        let n = targets.len();
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1).max(1) as f64).collect();
        let q: Vec<f64> = qs.iter().flat_map(|q| q.iter().copied()).collect();
        // The arm's joint names in the header, so that `cargo xtask fk` reads the file as is.
        let names = self
            .chain
            .joint_names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        Ok(Trajectory::new(t, q, 7)?.with_joint_names(names)?)
    }

    /// One demonstration: rendered scene, joint trajectory, task parameters.
    pub fn demo(
        &self,
        task: Task,
        p: &[f64],
        size: usize,
        name: String,
    ) -> crate::Result<Demonstration> {
        let rgb = render(&task.scene(p), &camera(), &shading(), size, size);
        Ok(Demonstration {
            name,
            scene: SceneImage::new(size, size, rgb)?,
            trajectory: self.trajectory(task, p)?,
            task_params: Some(p.to_vec()),
        })
    }

    /// The training split (3 per axis) and both test splits (4 and 5 per axis) of `task`.
    pub fn task(&self, task: Task, size: usize) -> crate::Result<Vec<Split>> {
        let (train, tests) = task.grids();
        let dims = task.ranges().len();
        let label = |n: usize| vec![n.to_string(); dims].join("x");
        let mut out = Vec::new();
        for (kind, n) in std::iter::once(("train", train)).chain(tests.iter().map(|&n| ("test", n)))
        {
            let demos = task
                .grid(n)
                .iter()
                .enumerate()
                .map(|(i, p)| self.demo(task, p, size, format!("demo_{i:03}")))
                .collect::<crate::Result<Vec<_>>>()?;
            out.push(Split {
                name: format!("{kind}_{}", label(n)),
                n,
                demos,
            });
        }
        Ok(out)
    }
}

/// Writes the splits of `task` under `out/<task>/<split>/` and a `dataset.json` describing the generator.
pub fn write_task(
    out: &Path,
    task: Task,
    size: usize,
    splits: &[Split],
    seed: u64,
) -> crate::Result<()> {
    let dir = out.join(task.name());
    for s in splits {
        nfmp::write_demos(&dir.join(&s.name), &s.demos)
            .with_context(|| format!("writing {}", s.name))?;
    }
    let meta = serde_json::json!({
        "task": task.name(),
        "parameters": task.param_names(),
        "ranges_m": task.ranges(),
        "splits": splits.iter().map(|s| serde_json::json!({"name": s.name, "per_axis": s.n, "demos": s.demos.len()})).collect::<Vec<_>>(),
        "image_size": size,
        "camera": camera(),
        "shading": shading(),
        "steps": STEPS,
        "robot": "franka panda (robot-io), tool link panda_hand_tcp, start = ready configuration",
        "q_ready_rad": Q_READY,
        "seed": seed,
        "note": "deterministic: the generator draws no random numbers; the seed is recorded only",
    });
    nf_io::write_atomic(
        &dir.join("dataset.json"),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )?;
    Ok(())
}
