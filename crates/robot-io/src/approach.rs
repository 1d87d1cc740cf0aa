//! Grasps to the arm: the pre-grasp → grasp approach as a joint trajectory, and the Panda's
//! inverse kinematics of a grasp from a [`GraspFile`].
//!
//! A grasp frame (origin at the tool centre point between the fingertips, approach +x, fingers
//! closing along z; see the crate README) is the Panda's `panda_grasp` link, which sits at
//! `panda_hand_tcp` (0.1034 m from the flange along the hand's z axis) with its axes renamed
//! (grasp x = tcp z, grasp y = tcp x, grasp z = tcp y); solving for `panda_grasp` applies the
//! TCP offset. The pre-grasp is the grasp backed off along its approach axis, `−x`, by
//! [`Approach::distance_m`].

use nalgebra::{Isometry3, Translation3};
use rand_chacha::ChaCha8Rng;

use crate::chain::Chain;
use crate::error::{Error, Result};
use crate::files::{GraspFile, JointTrajectory};
use crate::ik::{IkConfig, IkSolution, ik, ik_path};
use crate::panda::{PANDA_FINGER_JOINT, PANDA_GRASP_LINK, panda, panda_arm};

/// The Panda's ready pose (`panda_joint1..7`, rad), the seed of [`panda_grasp_ik`] and
/// [`panda_grasp_trajectory`]: `[0, −π/4, 0, −3π/4, 0, π/2, π/4]`.
pub const PANDA_READY_Q: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// Largest accepted [`Approach::steps`].
pub const MAX_APPROACH_STEPS: usize = 100_000;

/// The straight-line approach from the pre-grasp to the grasp.
#[derive(Clone, Debug, PartialEq)]
pub struct Approach {
    /// Distance of the pre-grasp behind the grasp along the approach axis (m).
    pub distance_m: f64,
    /// Samples of the trajectory, the pre-grasp and the grasp included (at least 2).
    pub steps: usize,
    /// Time from the pre-grasp to the grasp (s); samples are evenly spaced in time, along a
    /// minimum-jerk profile `10τ³ − 15τ⁴ + 6τ⁵` in space (at rest at both ends).
    pub duration_s: f64,
}

impl Default for Approach {
    fn default() -> Self {
        Approach {
            distance_m: 0.10,
            steps: 21,
            duration_s: 2.0,
        }
    }
}

impl Approach {
    /// Checks the options: a finite non-negative distance, 2 to [`MAX_APPROACH_STEPS`] steps,
    /// a finite positive duration.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value, requirement| {
            Err(Error::BadApproach {
                field,
                value,
                requirement,
            })
        };
        if !(self.distance_m.is_finite() && self.distance_m >= 0.0) {
            return bad("distance_m", self.distance_m, "finite and non-negative");
        }
        if !(2..=MAX_APPROACH_STEPS).contains(&self.steps) {
            return bad("steps", self.steps as f64, "2 to 100000");
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return bad("duration_s", self.duration_s, "finite and positive");
        }
        Ok(())
    }

    /// The poses of the approach, from the pre-grasp to `base_from_grasp`.
    pub fn poses(&self, base_from_grasp: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let n = self.steps.max(2);
        (0..n)
            .map(|i| {
                let tau = i as f64 / (n - 1) as f64;
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                base_from_grasp * Translation3::new(-(1.0 - s) * self.distance_m, 0.0, 0.0)
            })
            .collect()
    }

    /// The sample times (s), from 0 to [`Approach::duration_s`].
    pub fn times_s(&self) -> Vec<f64> {
        let n = self.steps.max(2);
        (0..n)
            .map(|i| self.duration_s * i as f64 / (n - 1) as f64)
            .collect()
    }
}

fn unreachable(what: String, s: &IkSolution, config: &IkConfig) -> Error {
    Error::Unreachable {
        what,
        position_error_m: s.position_error_m,
        rotation_error_rad: s.rotation_error_rad,
        position_tolerance_m: config.position_tolerance_m,
        rotation_tolerance_rad: config.rotation_tolerance_rad,
    }
}

/// The joint trajectory that moves `link` of `chain` in a straight line from the pre-grasp
/// (`base_from_grasp` backed off along its `−x` by `approach.distance_m`) to `base_from_grasp`:
/// the pre-grasp is solved by [`ik`] from `seed` (with `config`'s random restarts drawn from
/// `rng`), the line by [`ik_path`] from there. An unreachable pre-grasp or step is an error.
pub fn approach_trajectory(
    chain: &Chain,
    link: usize,
    base_from_grasp: &Isometry3<f64>,
    approach: &Approach,
    seed: &[f64],
    config: &IkConfig,
    rng: &mut ChaCha8Rng,
) -> Result<JointTrajectory> {
    approach.validate()?;
    let poses = approach.poses(base_from_grasp);
    let pre = ik(chain, link, &poses[0], seed, config, rng)?;
    if !pre.success {
        return Err(unreachable(
            format!("the pre-grasp ({} m before the grasp)", approach.distance_m),
            &pre,
            config,
        ));
    }
    let qs = ik_path(chain, link, &poses, pre.q.as_slice(), config)?;
    Ok(JointTrajectory {
        robot: chain.name().to_string(),
        joint_names: chain.joint_names().iter().map(|s| s.to_string()).collect(),
        times_s: approach.times_s(),
        positions: qs.iter().map(|q| q.iter().copied().collect()).collect(),
    })
}

/// The 7-joint arm for grasp `index` of `file` (fingers at half its width), the grasp pose in
/// the arm's base, and the finger travel.
fn panda_setup(
    file: &GraspFile,
    index: usize,
    base_from_frame: &Isometry3<f64>,
) -> Result<(Chain, usize, Isometry3<f64>, f64)> {
    let grasp = file.grasps.get(index).ok_or(Error::NoGrasp {
        index,
        count: file.grasps.len(),
    })?;
    let travel = 0.5 * grasp.width;
    if !(0.0..=0.04).contains(&travel) {
        return Err(Error::BadOpening {
            gripper: "franka_hand".to_string(),
            opening_m: grasp.width,
            max_opening_m: 0.08,
        });
    }
    let arm = panda_arm(travel)?;
    let link = arm.link_index(PANDA_GRASP_LINK)?;
    Ok((arm, link, base_from_frame * grasp.pose(), travel))
}

/// Inserts the finger travel into 7-joint arm vectors, giving `panda()`'s 8-joint vectors.
fn with_finger(rows: &mut [Vec<f64>], travel: f64) -> Result<Vec<String>> {
    let full = panda()?;
    let names: Vec<String> = full.joint_names().iter().map(|s| s.to_string()).collect();
    let at = full.joint_index(PANDA_FINGER_JOINT)?;
    for row in rows {
        row.insert(at, travel);
    }
    Ok(names)
}

/// The Panda's joint vector (8 entries, `panda()`'s order: 7 arm joints, then the finger travel
/// at half the grasp's width) that puts the grasp frame `panda_grasp` at grasp `index` of
/// `file`; `base_from_frame` places the file's frame in the robot base `panda_link0`.
/// Solved from [`PANDA_READY_Q`] with `config`'s restarts. Errors name the grasp; an
/// unreachable grasp is [`Error::Unreachable`] inside [`Error::Grasp`].
pub fn panda_grasp_ik(
    file: &GraspFile,
    index: usize,
    base_from_frame: &Isometry3<f64>,
    config: &IkConfig,
    rng: &mut ChaCha8Rng,
) -> Result<IkSolution> {
    let wrap = |e| Error::Grasp {
        index,
        reason: Box::new(e),
    };
    let (arm, link, target, travel) = panda_setup(file, index, base_from_frame).map_err(wrap)?;
    let mut s = ik(&arm, link, &target, &PANDA_READY_Q, config, rng).map_err(wrap)?;
    if !s.success {
        return Err(wrap(unreachable("the grasp".to_string(), &s, config)));
    }
    let mut rows = vec![s.q.iter().copied().collect::<Vec<f64>>()];
    with_finger(&mut rows, travel).map_err(wrap)?;
    s.q = nalgebra::DVector::from_vec(rows.remove(0));
    Ok(s)
}

/// The Panda's pre-grasp → grasp trajectory ([`approach_trajectory`] on `panda_grasp`, seeded
/// from [`PANDA_READY_Q`]) for grasp `index` of `file`, with `panda()`'s 8 joints (the finger
/// travel, half the grasp's width, constant); `base_from_frame` places the file's frame in
/// `panda_link0`. Errors name the grasp.
pub fn panda_grasp_trajectory(
    file: &GraspFile,
    index: usize,
    base_from_frame: &Isometry3<f64>,
    approach: &Approach,
    config: &IkConfig,
    rng: &mut ChaCha8Rng,
) -> Result<JointTrajectory> {
    let wrap = |e| Error::Grasp {
        index,
        reason: Box::new(e),
    };
    let (arm, link, target, travel) = panda_setup(file, index, base_from_frame).map_err(wrap)?;
    let mut traj = approach_trajectory(&arm, link, &target, approach, &PANDA_READY_Q, config, rng)
        .map_err(wrap)?;
    traj.joint_names = with_finger(&mut traj.positions, travel).map_err(wrap)?;
    traj.robot = panda().map_err(wrap)?.name().to_string();
    Ok(traj)
}
