//! The baselines of the grasp-transfer evaluation (issue 14) on the same scenes as the
//! local-surface model, and the report's side-by-side table with counts and 95 % Wilson
//! intervals.
//!
//! - [`Method::Local`]: the part model (the method).
//! - [`Method::Whole`]: the whole-object self-aligning model of the same training objects
//!   (`grasp_transfer::baselines::whole_object_config`), fitted from the same candidate frame,
//!   the demonstrated grasp carried through the fitted pose.
//! - [`Method::Icp`]: point-to-plane ICP of the demonstration object's surface (training object
//!   0, whose part frame is the demonstrated grasp) onto the observed cloud, started at the same
//!   candidate frame and 7 seeded turns of it, best by residual
//!   (`grasp_transfer::baselines::icp_transfer`).

use std::fmt::Write as _;

use grasp_transfer::baselines::{DemoSurface, IcpConfig, WHOLE_OBJECT_RADIUS, icp_transfer};
use grasp_transfer::parts::Part;
use grasp_transfer::{PartModel, TransferConfig};
use nalgebra::{Isometry3, Point3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::Observation;
use super::evaluate::{ObjectResult, SUCCESS_DEG, SUCCESS_MM, mean, median};
use crate::Progress;
use crate::error::Context;
use grasp_transfer::frames::{grasp_rotation_error, translation_error};

/// A grasp-transfer method of the evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The local-surface part model (the method).
    Local,
    /// The whole-object self-aligning model (baseline).
    Whole,
    /// Point-to-plane ICP of the demonstration object (baseline).
    Icp,
}

impl Method {
    /// All three, in the report's order.
    pub const ALL: [Method; 3] = [Method::Local, Method::Whole, Method::Icp];

    /// Lower-case name (`local`, `whole`, `icp`), as `--method` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Method::Local => "local",
            Method::Whole => "whole",
            Method::Icp => "icp",
        }
    }

    /// The method of a name.
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The report's description.
    pub fn label(self) -> &'static str {
        match self {
            Method::Local => "local surface (part model)",
            Method::Whole => "whole-object model",
            Method::Icp => "ICP of the demo object",
        }
    }
}

/// 95 % Wilson score interval of `successes` out of `n` trials (z = 1.96); `(0, 1)` for `n = 0`.
pub fn wilson(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// `k/n [lo–hi %]`: a success count with its 95 % Wilson interval.
pub fn rate_cell(successes: usize, n: usize) -> String {
    let (lo, hi) = wilson(successes, n);
    format!("{successes}/{n} [{:.0}–{:.0} %]", lo * 100.0, hi * 100.0)
}

/// What the baselines need for one part: the whole-object model (if [`Method::Whole`] runs) and
/// the demonstration surface (if [`Method::Icp`] runs).
pub struct PartBaselines<'a> {
    /// The methods to run, in report order.
    pub methods: Vec<Method>,
    /// The whole-object model of the part's training objects.
    pub whole: Option<&'a PartModel>,
    /// The demonstration object's surface in its part frame.
    pub demo: Option<DemoSurface>,
    /// ICP settings.
    pub icp: IcpConfig,
}

impl<'a> PartBaselines<'a> {
    /// The baselines of `part` whose local model is `local`: the demonstration object is the
    /// local model's training object 0 (its seed and instance count from the model's config).
    pub fn new(
        part: Part,
        local: &PartModel,
        methods: &[Method],
        whole: Option<&'a PartModel>,
        seed: u64,
    ) -> crate::Result<Self> {
        let icp = IcpConfig::standard(seed);
        let demo = if methods.contains(&Method::Icp) {
            let cfg = &local.train_config;
            let objects = grasp_transfer::parts::training_objects(part, cfg.instances, cfg.seed);
            let obj = objects
                .first()
                .ok_or(crate::Error::NoDemonstration { part: part.name() })?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(77));
            Some(
                DemoSurface::of_object(obj, part.kind(), icp.model_points, &mut rng)
                    .with_context(|| format!("sampling the {} demonstration", part.name()))?,
            )
        } else {
            None
        };
        if methods.contains(&Method::Whole) && whole.is_none() {
            return Err(crate::Error::MissingWholeModel { part: part.name() });
        }
        Ok(Self {
            methods: methods.to_vec(),
            whole,
            demo,
            icp,
        })
    }

    /// Whether `m` runs.
    pub fn runs(&self, m: Method) -> bool {
        self.methods.contains(&m)
    }

    /// Runs the baseline `method` (whole or icp) from `candidate` on `cloud`; returns the grasp,
    /// whether the open hand there is free of observed points, the seconds and a fit score.
    /// `Ok(None)` when the method returned no grasp.
    pub fn run(
        &self,
        method: Method,
        cloud: &[Point3<f64>],
        candidate: &Isometry3<f64>,
        transfer_cfg: &TransferConfig,
    ) -> crate::Result<Option<(Isometry3<f64>, bool, f64, f64)>> {
        match method {
            Method::Local => Ok(None),
            Method::Whole => {
                let Some(model) = self.whole else {
                    return Ok(None);
                };
                let mut cfg = transfer_cfg.clone();
                cfg.radius = WHOLE_OBJECT_RADIUS;
                let r = grasp_transfer::transfer(model, cloud, &[*candidate], &cfg)
                    .context("the whole-object baseline")?;
                Ok(r.grasps.first().map(|g| {
                    (
                        g.world_from_gripper,
                        g.colliding_points == Some(0),
                        r.seconds,
                        g.fit_loss,
                    )
                }))
            }
            Method::Icp => {
                let Some(demo) = &self.demo else {
                    return Ok(None);
                };
                let r =
                    icp_transfer(demo, cloud, candidate, &self.icp).context("the ICP baseline")?;
                let free =
                    grasp_transfer::gripper::colliding_points(&r.world_from_gripper, cloud) == 0;
                Ok(Some((r.world_from_gripper, free, r.seconds, r.residual)))
            }
        }
    }
}

impl PartBaselines<'_> {
    /// Runs every baseline of [`Self::methods`] on object `k` of `category` (observation `obs`)
    /// from `candidate`, reporting a progress line each; returns their results (a method that
    /// returned no grasp has none). With a `physics` checker that covers object `k`, each
    /// baseline's grasp is simulated as the local method's is.
    #[allow(clippy::too_many_arguments)]
    pub fn run_baselines(
        &self,
        part: Part,
        category: &str,
        k: usize,
        obs: &Observation,
        candidate: &Isometry3<f64>,
        cfg: &TransferConfig,
        mut physics: Option<&mut super::physics::PhysicsChecker>,
        progress: Progress,
    ) -> crate::Result<Vec<ObjectResult>> {
        let mut out = Vec::new();
        for m in [Method::Whole, Method::Icp] {
            if !self.runs(m) {
                continue;
            }
            let Some((g, collision_free, secs, score)) = self.run(m, &obs.cloud, candidate, cfg)?
            else {
                progress(&format!(
                    "  {} {category} #{k} {}: no grasp",
                    part.name(),
                    m.name()
                ));
                continue;
            };
            let te = translation_error(&g, &obs.world_from_part) * 1e3;
            let re = grasp_rotation_error(&g, &obs.world_from_part).to_degrees();
            let label = format!("{} on a {category} (candidate)", m.label());
            let phys = super::physics::simulate_covered(
                physics.as_deref_mut(),
                k,
                obs,
                &g,
                &label,
                false,
            )?;
            progress(&format!(
                "  {} {category:<8} #{k} {:<22} {te:7.1} mm {re:6.1}°  {} pts  {secs:.1} s{}",
                part.name(),
                format!("{} (candidate)", m.name()),
                obs.cloud.len(),
                phys.as_ref()
                    .map_or(String::new(), |p| format!("  physics: {}", p.outcome))
            ));
            out.push(ObjectResult {
                category: category.to_string(),
                setting: "candidate ±10°, ±1 cm".to_string(),
                method: m.name().to_string(),
                translation_mm: te,
                rotation_deg: re,
                success: te <= SUCCESS_MM && re <= SUCCESS_DEG,
                collision_free,
                seconds: secs,
                points: obs.cloud.len(),
                fit_loss: score,
                physics: phys,
            });
        }
        Ok(out)
    }
}

/// The report's side-by-side table: per part and category, each method's success (count and
/// interval), errors, collision-free rate and time, on the candidate setting.
pub fn methods_section(md: &mut String, all: &[(Part, Vec<ObjectResult>)], methods: &[Method]) {
    let _ = writeln!(md, "\n## Methods side by side (one perturbed candidate)\n");
    let _ = writeln!(
        md,
        "The same objects, views and candidate frame (true part frame perturbed by 10° and 1 cm) for every method. Success: ≤ {SUCCESS_MM} mm and ≤ {SUCCESS_DEG}° (geometric); in brackets the 95 % Wilson interval."
    );
    let _ = writeln!(
        md,
        "*whole-object model*: the self-aligning SDF model of the whole training objects (same instances, epochs and data as the part model; poses learned, no scales, latent ×2, ball radius {WHOLE_OBJECT_RADIUS} about the part frame), fitted from the candidate; *ICP of the demo object*: rigid point-to-plane ICP of the demonstration object's surface (5000 points) onto the cloud (1000 points), from the candidate and 7 seeded turns of up to 45° about the cloud's centroid, best by capped squared residual (pairs ≤ 2 cm).\n"
    );
    let _ = write!(md, "| part | category | n |");
    for m in methods {
        let _ = write!(
            md,
            " {}: success | physics success | t mm (med / mean) | r ° (med / mean) | free | s |",
            m.label()
        );
    }
    let _ = writeln!(md);
    let _ = write!(md, "|---|---|---|");
    for _ in methods {
        let _ = write!(md, "---|---|---|---|---|---|");
    }
    let _ = writeln!(md);
    // (geometric successes, n, physics successes, simulated) per method.
    let mut totals = vec![(0usize, 0usize, 0usize, 0usize); methods.len()];
    for (part, res) in all {
        let mut cats: Vec<&str> = Vec::new();
        for r in res {
            if !cats.contains(&r.category.as_str()) {
                cats.push(&r.category);
            }
        }
        for cat in cats {
            let n = res
                .iter()
                .filter(|r| r.category == cat && r.setting.starts_with("candidate"))
                .filter(|r| r.method == Method::Local.name())
                .count();
            let _ = write!(md, "| {} | {cat} | {n} |", part.name());
            for (mi, m) in methods.iter().enumerate() {
                let sel: Vec<&ObjectResult> = res
                    .iter()
                    .filter(|r| {
                        r.category == cat
                            && r.setting.starts_with("candidate")
                            && r.method == m.name()
                    })
                    .collect();
                let t: Vec<f64> = sel.iter().map(|r| r.translation_mm).collect();
                let a: Vec<f64> = sel.iter().map(|r| r.rotation_deg).collect();
                let succ = sel.iter().filter(|r| r.success).count();
                let simulated: Vec<bool> = sel
                    .iter()
                    .filter_map(|r| r.physics.as_ref().map(|p| p.success))
                    .collect();
                let phys_cell = if simulated.is_empty() {
                    "–".to_string()
                } else {
                    let ok = simulated.iter().filter(|s| **s).count();
                    totals[mi].2 += ok;
                    totals[mi].3 += simulated.len();
                    rate_cell(ok, simulated.len())
                };
                let free = sel.iter().filter(|r| r.collision_free).count();
                let secs = mean(&sel.iter().map(|r| r.seconds).collect::<Vec<_>>());
                totals[mi].0 += succ;
                totals[mi].1 += sel.len();
                let _ = write!(
                    md,
                    " {} | {phys_cell} | {:.1} / {:.1} | {:.1} / {:.1} | {free}/{} | {secs:.1} |",
                    rate_cell(succ, sel.len()),
                    median(&t),
                    mean(&t),
                    median(&a),
                    mean(&a),
                    sel.len()
                );
            }
            let _ = writeln!(md);
        }
    }
    let _ = write!(md, "| all | all | |");
    for (s, n, ps, pn) in &totals {
        let phys = if *pn == 0 {
            "–".to_string()
        } else {
            rate_cell(*ps, *pn)
        };
        let _ = write!(md, " {} | {phys} | | | | |", rate_cell(*s, *n));
    }
    let _ = writeln!(md);
    let _ = writeln!(
        md,
        "\nA method that returned no grasp for an object (a failed fit) has no row for it, so its n can be smaller; the first n column is the local model's. *Physics success*: the grasps simulated in rapier3d (section below; `–` without `--physics`), with their 95 % Wilson interval."
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_intervals_match_hand_computed_values() {
        // Hand computation with z = 1.96: for k/n the centre is (p + z²/2n)/(1 + z²/n) and the
        // half-width z/(1 + z²/n)·√(p(1−p)/n + z²/4n²).
        // 0/10: centre 0.19207/1.38416 = 0.13876, half 0.13876 → [0, 0.27753].
        let (lo, hi) = wilson(0, 10);
        assert!(lo.abs() < 1e-9 && (hi - 0.277_53).abs() < 1e-4, "{lo} {hi}");
        // 5/10: centre 0.5, half 1.96/1.38416·√(0.025 + 0.0096040) = 0.26340 → [0.23660, 0.76340].
        let (lo, hi) = wilson(5, 10);
        assert!(
            (lo - 0.236_60).abs() < 1e-4 && (hi - 0.763_40).abs() < 1e-4,
            "{lo} {hi}"
        );
        // 6/6: symmetric to 0/6 → [0.60967, 1].
        let (lo, hi) = wilson(6, 6);
        assert!(
            (lo - 0.609_67).abs() < 1e-4 && (hi - 1.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        // 3/6: centre 0.5, half 1.96/1.64027·√(0.041667 + 0.026677) = 0.31239 → [0.18761, 0.81239].
        let (lo, hi) = wilson(3, 6);
        assert!(
            (lo - 0.187_61).abs() < 1e-4 && (hi - 0.812_39).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        assert_eq!(rate_cell(5, 10), "5/10 [24–76 %]");
    }

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(Method::from_name(m.name()), Some(m));
        }
        assert_eq!(Method::from_name("ndf"), None);
    }
}
