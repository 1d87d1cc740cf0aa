//! Inverse kinematics: damped least squares (Levenberg–Marquardt) with joint limits,
//! seeded random restarts, and a continuity mode for Cartesian paths.
//!
//! One iteration at joint vector `q`, with the link pose `base_from_link(q)` and the target
//! `base_from_target`: the error is `e = [w · log(R_target R_linkᵀ); p_target − p_link]`
//! (rotation first, base frame, `w` = [`IkConfig::orientation_weight`]), the step is
//! `Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e` with the geometric Jacobian `J` (rotation rows scaled by `w`),
//! and `q + Δq` is clamped to the joint limits.
//! A step that lowers `|e|²` is kept and λ shrinks; otherwise it is rejected and λ grows
//! (Levenberg–Marquardt damping, Nakamura & Hanafusa 1986; Wampler 1986; see Buss 2004,
//! "Introduction to inverse kinematics with Jacobian transpose, pseudoinverse and damped least
//! squares methods", §5).
//! When an attempt stalls, the next attempt starts from a random joint vector drawn uniformly
//! within the limits by the caller's seeded RNG.

use nalgebra::{DVector, Isometry3, Matrix6, Matrix6xX, Vector6};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chain::Chain;
use crate::error::{Error, Result};

/// Options of [`ik`] and [`ik_path`]. Defaults suit arms of about a metre's reach.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IkConfig {
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Random restarts after the attempt from the seed ([`ik`] only; [`ik_path`] never restarts).
    pub restarts: usize,
    /// Success when the position error is at most this (m) ...
    pub position_tolerance_m: f64,
    /// ... and the rotation error at most this (rad; ignored with `position_only`).
    pub rotation_tolerance_rad: f64,
    /// Metres of position error one radian of rotation error counts as in the step.
    pub orientation_weight: f64,
    /// Ignore the target's orientation.
    pub position_only: bool,
    /// Initial damping λ (m²).
    pub initial_damping: f64,
    /// Largest change of one joint in one iteration (rad or m); larger steps are scaled down.
    pub max_step: f64,
    /// [`ik_path`] only: largest allowed change of any joint between consecutive path steps.
    pub max_joint_jump: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            max_iterations: 150,
            restarts: 30,
            position_tolerance_m: 1e-5,
            rotation_tolerance_rad: 1e-4,
            orientation_weight: 0.5,
            position_only: false,
            initial_damping: 1e-3,
            max_step: 0.5,
            max_joint_jump: 0.5,
        }
    }
}

/// Largest accepted [`IkConfig::max_iterations`].
pub const MAX_IK_ITERATIONS: usize = 100_000;
/// Largest accepted [`IkConfig::restarts`].
pub const MAX_IK_RESTARTS: usize = 10_000;
/// Largest accepted number of iterations of one [`ik`] call over all its attempts,
/// `max_iterations × (restarts + 1)` (about ten seconds for the Panda).
pub const MAX_IK_TOTAL_ITERATIONS: usize = 10_000_000;
/// The damping λ above which a step is given up as stalled (m²); also the largest accepted
/// [`IkConfig::initial_damping`].
pub const MAX_IK_DAMPING: f64 = 1e6;
/// The smallest damping λ a successful step shrinks it to (m²).
const MIN_IK_DAMPING: f64 = 1e-12;
/// Most damping increases within one iteration: from [`MIN_IK_DAMPING`] to
/// [`MAX_IK_DAMPING`] in factors of 10 takes 18; the cap makes the loop's end explicit.
const MAX_DAMPING_INCREASES: usize = 64;

impl IkConfig {
    /// Checks every option: damping in `(0, MAX_IK_DAMPING]`, iteration and restart counts at
    /// most [`MAX_IK_ITERATIONS`] and [`MAX_IK_RESTARTS`] and their product at most
    /// [`MAX_IK_TOTAL_ITERATIONS`], tolerances and the orientation
    /// weight finite and non-negative, step and jump bounds finite and positive.
    /// [`ik`] and [`ik_path`] call it first, so a bad configuration is an error, never a hang.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, value: f64, requirement: &'static str| {
            Err(Error::BadIkConfig {
                field,
                value,
                requirement,
            })
        };
        if self.max_iterations > MAX_IK_ITERATIONS {
            return bad(
                "max_iterations",
                self.max_iterations as f64,
                "at most 100000",
            );
        }
        if self.restarts > MAX_IK_RESTARTS {
            return bad("restarts", self.restarts as f64, "at most 10000");
        }
        let total = self.max_iterations.saturating_mul(self.restarts + 1);
        if total > MAX_IK_TOTAL_ITERATIONS {
            return bad(
                "max_iterations",
                self.max_iterations as f64,
                "such that max_iterations × (restarts + 1) is at most 10000000",
            );
        }
        let d = self.initial_damping;
        if !(d > 0.0 && d <= MAX_IK_DAMPING) {
            return bad("initial_damping", d, "positive, finite and at most 1e6 m²");
        }
        for (field, value) in [
            ("position_tolerance_m", self.position_tolerance_m),
            ("rotation_tolerance_rad", self.rotation_tolerance_rad),
            ("orientation_weight", self.orientation_weight),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, value, "finite and non-negative");
            }
        }
        for (field, value) in [
            ("max_step", self.max_step),
            ("max_joint_jump", self.max_joint_jump),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, value, "finite and positive");
            }
        }
        Ok(())
    }
}

/// The result of one [`ik`] call: the best joint vector found and how good it is.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint vector (length [`Chain::dof`]); the best one found even when `success` is false.
    pub q: DVector<f64>,
    /// Both tolerances met.
    pub success: bool,
    /// `|p_target − p_link|` at `q` (m).
    pub position_error_m: f64,
    /// Angle of `R_target R_linkᵀ` at `q` (rad).
    pub rotation_error_rad: f64,
    /// Iterations over all attempts.
    pub iterations: usize,
    /// Attempts made (1 + restarts used).
    pub attempts: usize,
}

/// Reusable buffers of one solve, so iterations do not allocate.
struct Workspace {
    frames: Vec<Isometry3<f64>>,
    jacobian: Matrix6xX<f64>,
    q: Vec<f64>,
    q_new: Vec<f64>,
    dq: Vec<f64>,
}

struct Attempt {
    cost: f64,
    position_error_m: f64,
    rotation_error_rad: f64,
    success: bool,
    iterations: usize,
}

fn error_vector(
    base_from_link: &Isometry3<f64>,
    base_from_target: &Isometry3<f64>,
    config: &IkConfig,
) -> (Vector6<f64>, f64, f64) {
    let dp = base_from_target.translation.vector - base_from_link.translation.vector;
    let dr = (base_from_target.rotation * base_from_link.rotation.inverse()).scaled_axis();
    let w = if config.position_only {
        0.0
    } else {
        config.orientation_weight
    };
    let e = Vector6::new(w * dr.x, w * dr.y, w * dr.z, dp.x, dp.y, dp.z);
    (e, dp.norm(), dr.norm())
}

fn converged(pos: f64, rot: f64, config: &IkConfig) -> bool {
    pos <= config.position_tolerance_m
        && (config.position_only || rot <= config.rotation_tolerance_rad)
}

fn clamp_to_limits(chain: &Chain, q: &mut [f64]) {
    for (v, joint) in q.iter_mut().zip(chain.independent_joints()) {
        *v = v.clamp(joint.limits.lower, joint.limits.upper);
    }
}

/// One damped-least-squares descent from `ws.q`; leaves the best joint vector in `ws.q`.
fn descend(
    chain: &Chain,
    link: usize,
    base_from_target: &Isometry3<f64>,
    config: &IkConfig,
    ws: &mut Workspace,
) -> Attempt {
    clamp_to_limits(chain, &mut ws.q);
    chain.fk_unchecked(&ws.q, &mut ws.frames);
    let (mut e, mut pos, mut rot) = error_vector(&ws.frames[link], base_from_target, config);
    let mut cost = e.norm_squared();
    let mut lambda = config.initial_damping;
    let w = if config.position_only {
        0.0
    } else {
        config.orientation_weight
    };
    let mut iterations = 0;
    while iterations < config.max_iterations && !converged(pos, rot, config) {
        iterations += 1;
        chain.jacobian_from_frames(link, &ws.frames, &mut ws.jacobian);
        for mut col in ws.jacobian.column_iter_mut() {
            for r in 0..3 {
                col[r] *= w;
            }
        }
        // J Jᵀ, accumulated column by column so that nothing is allocated.
        let mut jjt = Matrix6::<f64>::zeros();
        for col in ws.jacobian.column_iter() {
            jjt += col * col.transpose();
        }
        let mut accepted = false;
        // λ > 0 (validated) grows tenfold per rejection until it passes MAX_IK_DAMPING.
        for _ in 0..MAX_DAMPING_INCREASES {
            let a = jjt + Matrix6::identity() * lambda;
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                if lambda > MAX_IK_DAMPING {
                    break;
                }
                continue;
            };
            let y = chol.solve(&e);
            let mut largest = 0.0f64;
            for (i, col) in ws.jacobian.column_iter().enumerate() {
                ws.dq[i] = col.dot(&y);
                largest = largest.max(ws.dq[i].abs());
            }
            let scale = if largest > config.max_step {
                config.max_step / largest
            } else {
                1.0
            };
            for i in 0..ws.q.len() {
                ws.q_new[i] = ws.q[i] + scale * ws.dq[i];
            }
            clamp_to_limits(chain, &mut ws.q_new);
            let base_from_link = chain.link_pose_unchecked(&ws.q_new, link);
            let (e_new, pos_new, rot_new) = error_vector(&base_from_link, base_from_target, config);
            let cost_new = e_new.norm_squared();
            if cost_new < cost {
                std::mem::swap(&mut ws.q, &mut ws.q_new);
                (e, pos, rot, cost) = (e_new, pos_new, rot_new, cost_new);
                lambda = (lambda * 0.3).max(MIN_IK_DAMPING);
                accepted = true;
                break;
            }
            lambda *= 10.0;
            if lambda > MAX_IK_DAMPING {
                break;
            }
        }
        if !accepted {
            break; // Stalled in a local minimum (or against a limit).
        }
        chain.fk_unchecked(&ws.q, &mut ws.frames);
    }
    Attempt {
        cost,
        position_error_m: pos,
        rotation_error_rad: rot,
        success: converged(pos, rot, config),
        iterations,
    }
}

fn check_target(base_from_target: &Isometry3<f64>) -> Result<()> {
    let h = base_from_target.to_homogeneous();
    if let Some(index) = h.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: "ik target",
            index,
        });
    }
    Ok(())
}

/// Solves `base_from_link(q) = base_from_target` for the link with index `link`, starting at
/// `seed` (length [`Chain::dof`]) and then from up to [`IkConfig::restarts`] random joint
/// vectors drawn by `rng`; only the joints that move `link` change (seed values outside the
/// limits are clamped to them).
/// Returns the first solution within tolerance, or the best attempt with `success = false`.
pub fn ik(
    chain: &Chain,
    link: usize,
    base_from_target: &Isometry3<f64>,
    seed: &[f64],
    config: &IkConfig,
    rng: &mut ChaCha8Rng,
) -> Result<IkSolution> {
    config.validate()?;
    chain.check_q(seed)?;
    chain.check_link(link)?;
    check_target(base_from_target)?;
    let moving = chain.joints_moving(link)?;
    let limits = chain.limits();
    let n = chain.dof();
    let mut ws = Workspace {
        frames: vec![Isometry3::identity(); chain.num_links()],
        jacobian: Matrix6xX::zeros(n),
        q: seed.to_vec(),
        q_new: vec![0.0; n],
        dq: vec![0.0; n],
    };
    let mut best: Option<(Attempt, Vec<f64>)> = None;
    let mut iterations = 0;
    let mut attempts = 0;
    for attempt in 0..=config.restarts {
        if attempt > 0 {
            ws.q.copy_from_slice(seed);
            for &i in &moving {
                let l = &limits[i];
                let (lo, hi) = if l.lower.is_finite() && l.upper.is_finite() {
                    (l.lower, l.upper)
                } else {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                };
                ws.q[i] = if hi <= lo {
                    lo
                } else if (hi - lo).is_finite() {
                    rng.random_range(lo..hi)
                } else {
                    // Limits near ±f64::MAX: `random_range` would panic on the infinite width.
                    let t: f64 = rng.random();
                    (lo * (1.0 - t) + hi * t).clamp(lo, hi)
                };
            }
        }
        let result = descend(chain, link, base_from_target, config, &mut ws);
        iterations += result.iterations;
        attempts += 1;
        let better = best.as_ref().is_none_or(|(b, _)| result.cost < b.cost);
        let success = result.success;
        if better {
            best = Some((result, ws.q.clone()));
        }
        if success {
            break;
        }
    }
    let (b, q) = best.expect("at least one attempt runs");
    // A residual overflows only for targets or limits near the range of f64; it is reported,
    // never returned as a NaN or an infinity that a JSON writer would turn into `null`.
    if !(b.position_error_m.is_finite() && b.rotation_error_rad.is_finite()) {
        return Err(Error::IkResidual {
            position_error_m: b.position_error_m,
            rotation_error_rad: b.rotation_error_rad,
        });
    }
    Ok(IkSolution {
        q: DVector::from_vec(q),
        success: b.success,
        position_error_m: b.position_error_m,
        rotation_error_rad: b.rotation_error_rad,
        iterations,
        attempts,
    })
}

/// Converts a Cartesian path of `link` into a joint trajectory (continuity mode): step `i` is
/// solved from the solution of step `i − 1` (the first from `q0`), without random restarts, so
/// consecutive joint vectors stay close.
///
/// Returns one joint vector per target. Fails with [`Error::IkPath`] naming the step when a
/// step does not converge or any joint moves more than [`IkConfig::max_joint_jump`] between
/// consecutive steps (a branch switch the path cannot follow).
pub fn ik_path(
    chain: &Chain,
    link: usize,
    base_from_targets: &[Isometry3<f64>],
    q0: &[f64],
    config: &IkConfig,
) -> Result<Vec<DVector<f64>>> {
    config.validate()?;
    let config = IkConfig {
        restarts: 0,
        ..config.clone()
    };
    // With no restarts the RNG is never drawn from.
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut previous = q0.to_vec();
    let mut out = Vec::with_capacity(base_from_targets.len());
    let steps = base_from_targets.len();
    for (step, target) in base_from_targets.iter().enumerate() {
        let sol = ik(chain, link, target, &previous, &config, &mut rng)?;
        let fail = |reason: String| Error::IkPath {
            step,
            steps,
            reason,
            position_error_m: sol.position_error_m,
            rotation_error_rad: sol.rotation_error_rad,
        };
        if !sol.success {
            return Err(fail("did not converge from the previous step".to_string()));
        }
        let jump = sol
            .q
            .iter()
            .zip(&previous)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if step > 0 && jump > config.max_joint_jump {
            return Err(fail(format!(
                "a joint moved {jump:.3} between steps, more than max_joint_jump {}",
                config.max_joint_jump
            )));
        }
        previous.copy_from_slice(sol.q.as_slice());
        out.push(sol.q);
    }
    Ok(out)
}
