//! Physics-checked success of the evaluated grasps (issue 14): each transferred grasp is
//! simulated with `grasp-sim` (the Panda hand from its URDF closing on the test object's convex
//! decomposition on a table, lift 20 cm, hold) and counted as a success when the object comes
//! up between the fingers; the report gets a column per category, setting and method, and the
//! picture of one trial per part.
//!
//! The object is the test object's own mesh at the pose the view protocol placed it
//! (`Observation::world_from_object`, standing on the table plane z = 0); the grasp is the
//! evaluated one. Trial seeds are the evaluation seed plus a running count, so a run is
//! reproducible from its seed.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use grasp_sim::{DecompositionCache, DecompositionConfig, Hand, ObjectShape, Trial, TrialConfig};
use grasp_transfer::parts::Part;
use nalgebra::Isometry3;

use super::Observation;
use super::evaluate::ObjectResult;
use crate::Size;
use crate::error::Context;
use crate::figure::{Picture, PictureGrid, PictureRow};

/// What the physics check simulates, and how much of the evaluation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhysicsSettings {
    /// The trial protocol and its physical parameters.
    pub trial: TrialConfig,
    /// The convex decomposition of the test objects.
    pub decomposition: DecompositionConfig,
    /// Objects per category whose grasps are simulated (the first ones of each category).
    pub objects_per_category: usize,
}

impl PhysicsSettings {
    /// The settings of a run size: the default trial and decomposition; every object of the
    /// evaluation at every size (a trial costs well under a second, the decomposition of a new
    /// object about as much; see `docs/experiments.md`).
    pub fn for_size(size: Size) -> Self {
        PhysicsSettings {
            trial: TrialConfig::default(),
            decomposition: DecompositionConfig::default(),
            objects_per_category: match size {
                Size::Smoke => 1,
                Size::Quick => 100,
                Size::Full => 1000,
            },
        }
    }
}

/// `checker`'s trial of `world_from_grasp` on object `k` (see [`PhysicsChecker::check`]) when
/// there is a checker and it covers that object; `None` otherwise.
pub fn simulate_covered(
    checker: Option<&mut PhysicsChecker>,
    k: usize,
    obs: &Observation,
    world_from_grasp: &Isometry3<f64>,
    label: &str,
    keep: bool,
) -> crate::Result<Option<PhysicsResult>> {
    match checker {
        Some(c) if c.covers(k) => c
            .check(obs, world_from_grasp, label, keep)
            .with_context(|| format!("physics trial of the {label}"))
            .map(Some),
        _ => Ok(None),
    }
}

/// The physics result of one evaluated grasp.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhysicsResult {
    /// Outcome name (`success`, `starts in collision`, `missed`, `dropped`).
    pub outcome: String,
    /// The object came up with the hand, between both fingers.
    pub success: bool,
    /// The open hand intersected the object or the table at a start pose (not simulated).
    pub flagged: bool,
    /// Slip of the object in the hand from the end of closing to the end, mm (when closed on
    /// it).
    pub slip_mm: Option<f64>,
    /// How far the object rose, m.
    pub lift_m: f64,
    /// Mass of the simulated object, kg.
    pub object_mass_kg: f64,
    /// The trial's seed.
    pub seed: u64,
    /// Wall-clock time of the trial, decomposition excluded, s.
    pub seconds: f64,
    /// Wall-clock time of the object's decomposition (0 when it came from the cache), s.
    pub decomposition_seconds: f64,
}

/// One kept trial, for the report's pictures.
pub struct Example {
    /// Caption.
    pub label: String,
    /// The simulated object.
    pub shape: Arc<ObjectShape>,
    /// The trial.
    pub trial: Trial,
}

/// Runs the physics trials of one evaluation: the hand, the decompositions of the objects seen
/// so far, the seed counter and the kept examples.
pub struct PhysicsChecker {
    hand: Hand,
    cache: DecompositionCache,
    /// The settings it runs with.
    pub settings: PhysicsSettings,
    seed: u64,
    trials: u64,
    /// The first trial of each part, kept for the report's pictures.
    pub examples: Vec<Example>,
    /// The trial of each covered object's ground-truth part frame: `(part, category, result)`,
    /// the reference a transferred grasp is compared with.
    pub truth: Vec<(String, String, PhysicsResult)>,
}

impl PhysicsChecker {
    /// A checker with the Panda hand, trial seeds `seed + 0, seed + 1, …`.
    pub fn new(settings: PhysicsSettings, seed: u64) -> crate::Result<Self> {
        Ok(PhysicsChecker {
            hand: Hand::panda()?,
            cache: DecompositionCache::new(settings.decomposition.clone()),
            settings,
            seed,
            trials: 0,
            examples: Vec::new(),
            truth: Vec::new(),
        })
    }

    /// Whether object `k` (0-based) of a category is simulated.
    pub fn covers(&self, k: usize) -> bool {
        k < self.settings.objects_per_category
    }

    /// Simulates `world_from_grasp` on the observed object; keeps the trial as the example of
    /// `label` when `keep` is set.
    pub fn check(
        &mut self,
        obs: &Observation,
        world_from_grasp: &Isometry3<f64>,
        label: &str,
        keep: bool,
    ) -> crate::Result<PhysicsResult> {
        let start = Instant::now();
        let before = self.cache.len();
        let name = format!("test {}", obs.object.category.name());
        let shape = self.cache.get(&obs.object.mesh, &name)?;
        let decomposition_seconds = if self.cache.len() > before {
            start.elapsed().as_secs_f64()
        } else {
            0.0
        };
        let seed = self.seed.wrapping_add(self.trials);
        self.trials += 1;
        let t0 = Instant::now();
        let trial = grasp_sim::run_trial(
            &self.hand,
            &shape,
            &obs.world_from_object,
            world_from_grasp,
            &self.settings.trial,
            seed,
        )?;
        let seconds = t0.elapsed().as_secs_f64();
        let result = PhysicsResult {
            outcome: trial.outcome.name().to_string(),
            success: trial.outcome.is_success(),
            flagged: trial.outcome.is_flagged(),
            slip_mm: trial.slip_m.map(|s| s * 1e3),
            lift_m: trial.lift_achieved_m,
            object_mass_kg: trial.object_mass_kg,
            seed,
            seconds,
            decomposition_seconds,
        };
        if keep {
            self.examples.push(Example {
                label: format!("{label}: {}", result.outcome),
                shape,
                trial,
            });
        }
        Ok(result)
    }

    /// Simulates the ground-truth part frame of `obs` (the reference of its category's row).
    pub fn check_truth(&mut self, part: Part, obs: &Observation) -> crate::Result<()> {
        let r = self.check(obs, &obs.world_from_part, "ground truth", false)?;
        self.truth.push((
            part.name().to_string(),
            obs.object.category.name().to_string(),
            r,
        ));
        Ok(())
    }

    /// Writes each kept example's pictures into `figures` as `physics_<i>.svg` (before and
    /// after, captioned), adding `(file, caption)` to `figure_names`.
    pub fn write_figures(
        &self,
        figures: &Path,
        figure_names: &mut Vec<(String, String)>,
    ) -> crate::Result<()> {
        for (i, e) in self.examples.iter().enumerate() {
            let [before, after] =
                super::physics_figure::trial_pictures(&self.hand, &e.shape, &e.trial, 320)?;
            let end = if e.trial.after.is_some() {
                "the end of the hold"
            } else {
                "not simulated (the start pose is in collision)"
            };
            let grid = PictureGrid {
                title: format!("Physics trial: {}", e.label),
                scale: 1,
                rows: vec![PictureRow {
                    caption: "blue: the object's convex parts, red: the hand, grey: the table"
                        .into(),
                    pictures: vec![
                        Picture {
                            caption: "the open hand at the grasp".into(),
                            image: before,
                        },
                        Picture {
                            caption: end.into(),
                            image: after,
                        },
                    ],
                }],
            };
            let stem = format!("physics_{i}");
            crate::figure::write_files(figures, &grid.files(&stem)?)?;
            figure_names.push((
                format!("{stem}.svg"),
                format!(
                    "physics trial, {} (left: the open hand at the grasp, right: the end; blue: the object's convex parts, red: the hand)",
                    e.label
                ),
            ));
        }
        Ok(())
    }
}

/// The report's physics section: per part, category and setting, the simulated grasps'
/// success and how the others ended.
pub fn physics_section(
    md: &mut String,
    checker: &PhysicsChecker,
    all: &[(Part, Vec<ObjectResult>)],
) {
    let settings = &checker.settings;
    let t = &settings.trial;
    let _ = writeln!(md, "\n## Physics-checked grasp success\n");
    let _ = writeln!(
        md,
        "Each evaluated grasp of the first {} object(s) per category simulated in rapier3d (`grasp-sim`): the object's convex decomposition (V-HACD, resolution {}, at most {} parts) at {} kg/m³ resting on a table, the Panda hand from its URDF (kinematic hand body; fingers on prismatic joints, {} N each, the URDF effort unless set), friction {}, opened {} m behind the grasp along its approach axis, approach, close, lift {} m, hold {} s{}.",
        settings.objects_per_category.min(1000),
        settings.decomposition.resolution,
        settings.decomposition.max_convex_hulls,
        t.density_kg_m3,
        t.finger_force_n
            .map_or("20".to_string(), |f| format!("{f}")),
        t.friction,
        t.backoff_m,
        t.lift_m,
        t.hold_s,
        if t.shake.is_some() { ", shake" } else { "" }
    );
    let _ = writeln!(
        md,
        "Success: the object rose at least {:.0} % of the lift and both fingers still touch it. *Flagged*: the open hand intersects the object or the table at the grasp or at the start of the approach (not simulated, not a success). *Ground truth*: the same trial at the true part frame of the same objects, the reference a transferred grasp is measured against (a ground-truth frame that fails in physics is not a grasp this hand can hold).\n",
        100.0 * t.min_lift_fraction
    );
    let _ = writeln!(
        md,
        "| part | category | method | setting | simulated | physics success [95 % CI] | flagged | missed | dropped | median slip mm | s/trial | ground truth success |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (part, res) in all {
        let mut keys: Vec<(String, String, String)> = Vec::new();
        for r in res.iter().filter(|r| r.physics.is_some()) {
            let k = (r.category.clone(), r.method.clone(), r.setting.clone());
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for (cat, method, setting) in keys {
            let sel: Vec<&PhysicsResult> = res
                .iter()
                .filter(|r| r.category == cat && r.method == method && r.setting == setting)
                .filter_map(|r| r.physics.as_ref())
                .collect();
            let count = |name: &str| sel.iter().filter(|p| p.outcome == name).count();
            let mut slips: Vec<f64> = sel.iter().filter_map(|p| p.slip_mm).collect();
            slips.sort_by(f64::total_cmp);
            let slip = if slips.is_empty() {
                "–".to_string()
            } else {
                format!("{:.1}", slips[slips.len() / 2])
            };
            let secs = super::evaluate::mean(&sel.iter().map(|p| p.seconds).collect::<Vec<_>>());
            let n = sel.len();
            let truth: Vec<&PhysicsResult> = checker
                .truth
                .iter()
                .filter(|(p, c, _)| p == part.name() && *c == cat)
                .map(|(_, _, r)| r)
                .collect();
            let _ = writeln!(
                md,
                "| {} | {cat} | {} | {setting} | {n} | {} | {} | {} | {} | {slip} | {secs:.2} | {}/{} |",
                part.name(),
                super::baselines::Method::from_name(&method).map_or(method.as_str(), |m| m.label()),
                super::baselines::rate_cell(count("success"), n),
                count("starts in collision"),
                count("missed"),
                count("dropped"),
                truth.iter().filter(|r| r.success).count(),
                truth.len(),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
    use rand::SeedableRng;

    /// A procedural box and a top-down grasp of its centre, 3 cm below its top, with the
    /// fingers closing across its narrower horizontal side (a grasp with a known answer: the
    /// Panda opens 8 cm, the procedural boxes are narrower than that on one side).
    fn box_scene() -> (Observation, Isometry3<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let object = sdf_data::generate(sdf_data::Category::Box, &mut rng);
        let (lo, hi) = object.mesh.vertices.iter().fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), v| (lo.inf(&v.coords), hi.sup(&v.coords)),
        );
        let centre = 0.5 * (lo + hi);
        let ext = hi - lo;
        // Closing along the narrower of world x and y.
        let close = if ext.x < ext.y {
            Vector3::x()
        } else {
            Vector3::y()
        };
        assert!(
            ext.x.min(ext.y) < 0.075,
            "box {ext:?} too wide for the test"
        );
        let approach = -Vector3::z();
        let y = close.cross(&approach);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[approach, y, close]));
        let tcp = Vector3::new(centre.x, centre.y, hi.z - 0.03);
        let g = Isometry3::from_parts(tcp.into(), UnitQuaternion::from_rotation_matrix(&r));
        let obs = Observation {
            world_from_part: object.part(sdf_data::PartKind::Side).unwrap(),
            object,
            world_from_object: Isometry3::identity(),
            cloud: Vec::new(),
        };
        (obs, g)
    }

    #[test]
    fn a_centred_box_grasp_succeeds_and_one_far_away_misses() {
        let (obs, g) = box_scene();
        let mut c = PhysicsChecker::new(PhysicsSettings::for_size(Size::Smoke), 9).unwrap();
        let ok = c.check(&obs, &g, "centre", true).unwrap();
        assert!(ok.success, "{ok:?}");
        assert_eq!(ok.outcome, "success");
        assert!(ok.decomposition_seconds > 0.0);
        let far = Isometry3::translation(0.3, 0.0, 0.1) * g;
        let miss = c.check(&obs, &far, "far", false).unwrap();
        assert_eq!(miss.outcome, "missed", "{miss:?}");
        // The second trial reused the decomposition and took the next seed.
        assert_eq!(miss.decomposition_seconds, 0.0);
        assert_eq!((ok.seed, miss.seed), (9, 10));
        assert_eq!(c.examples.len(), 1);

        // The report row counts them.
        let row = |setting: &str, p: PhysicsResult| ObjectResult {
            category: "box".to_string(),
            setting: setting.to_string(),
            method: "local".to_string(),
            translation_mm: 0.0,
            rotation_deg: 0.0,
            success: true,
            collision_free: true,
            seconds: 0.0,
            points: 0,
            fit_loss: 0.0,
            physics: Some(p),
        };
        let all = vec![(
            Part::Cuboid,
            vec![row("candidate", ok), row("candidate", miss)],
        )];
        let mut md = String::new();
        physics_section(&mut md, &c, &all);
        assert!(
            // 1/2 with its Wilson interval, by hand: centre (0.5 + 1.9208/2)/(1 + 1.9208) = 0.5,
            // half-width 1.96/2.9208 · √(0.125 + 0.2401) = 0.4055 → [9 %, 91 %].
            md.contains(
                "| cuboid | box | local surface (part model) | candidate | 2 | 1/2 [9–91 %] | 0 | 1 | 0 |"
            ),
            "{md}"
        );
    }

    #[test]
    fn the_trial_picture_shows_both_moments() {
        let (obs, g) = box_scene();
        let mut c = PhysicsChecker::new(PhysicsSettings::for_size(Size::Smoke), 1).unwrap();
        c.check(&obs, &g, "centre", true).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut names = Vec::new();
        c.write_figures(dir.path(), &mut names).unwrap();
        assert_eq!(names.len(), 1);
        assert_eq!(names[0].0, "physics_0.svg");
        let svg = std::fs::read_to_string(dir.path().join(&names[0].0)).unwrap();
        assert!(svg.contains("the open hand at the grasp") && svg.contains("the end of the hold"));
        let panels = crate::figure::embedded(&svg);
        assert_eq!(panels.len(), 2);
        // Count strongly red pixels (the hand) in each panel: both draw it.
        let red = |img: &crate::figure::RgbImage| {
            assert_eq!((img.width, img.height), (320, 320));
            img.rgb
                .chunks(3)
                .filter(|p| p[0] > 200 && p[1] < 150 && p[2] < 150)
                .count()
        };
        let (a, b) = (red(&panels[0].2), red(&panels[1].2));
        assert!(a > 100 && b > 100, "{a} {b}");
    }
}
