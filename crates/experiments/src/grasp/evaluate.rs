//! The grasp-transfer evaluation: held-out mugs and other categories sharing each part, observed
//! by the virtual depth camera from 3 viewpoints with 1 mm noise; grasp errors against the
//! ground-truth part frames known from generation; the report.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use crate::error::Context;
use grasp_transfer::PartModel;
use grasp_transfer::frames::{grasp_rotation_error, perturb, translation_error};
use grasp_transfer::parts::Part;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::baselines::{Method, PartBaselines, methods_section, rate_cell};
use super::{Observation, ViewProtocol, observe, plot, rows, transfer_config};
use crate::{Outcome, Progress, Size};

/// Success threshold on the translation error (issue #6), millimetres.
pub const SUCCESS_MM: f64 = 10.0;
/// Success threshold on the rotation error (issue #6), degrees.
pub const SUCCESS_DEG: f64 = 15.0;

/// Errors of one transferred grasp on one observed object.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ObjectResult {
    /// Object category (`mug`, `kettle`, ...).
    pub category: String,
    /// Candidate setting (`candidate ±10°, ±1 cm`, `automatic search`, ...).
    pub setting: String,
    /// Method ([`Method::name`]: `local`, `whole`, `icp`).
    #[serde(default = "local_name")]
    pub method: String,
    /// Translation error of the best grasp, millimetres.
    pub translation_mm: f64,
    /// Rotation error of the best grasp (modulo the gripper's symmetry), degrees.
    pub rotation_deg: f64,
    /// Both errors within [`SUCCESS_MM`] and [`SUCCESS_DEG`].
    pub success: bool,
    /// The open hand at the best grasp contains no observed point.
    pub collision_free: bool,
    /// Wall-clock time of the transfer, seconds.
    pub seconds: f64,
    /// Points of the observed cloud.
    pub points: usize,
    /// Fit loss of the best grasp.
    pub fit_loss: f64,
    /// The physics trial of the best grasp (`--physics`; absent when not simulated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics: Option<super::physics::PhysicsResult>,
}

fn local_name() -> String {
    Method::Local.name().to_string()
}

/// Held-out objects per test category at `size` (issue 14: at least 6 in quick mode).
pub fn objects_per_category(size: Size) -> usize {
    match size {
        Size::Smoke => 1,
        Size::Quick => 6,
        Size::Full => 10,
    }
}

/// PNG of a cloud (grey), a local surface's vertices (blue) and grasps (red boxes).
pub fn scene_png(
    cloud: &[Point3<f64>],
    surface: &[Point3<f64>],
    grasps: &[Isometry3<f64>],
    truth: &[Isometry3<f64>],
) -> crate::Result<Vec<u8>> {
    let colored: Vec<(Isometry3<f64>, [u8; 3])> =
        grasps.iter().map(|g| (*g, [214, 39, 40])).collect();
    plot::grasp_view(
        cloud,
        surface,
        &colored,
        truth,
        Vector3::new(1.0, -0.8, 0.9),
        480,
    )
}

/// Mean of `v` (NaN when empty).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Median of `v` (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// Errors (mm, degrees) of `g` against the nearest frame equivalent to the true rim frame
/// under the object's rotational symmetry about its vertical axis (the true frame turned about
/// the object's z axis, 0.5° grid, nearest by translation).
fn nearest_rim_error(g: &Isometry3<f64>, obs: &Observation) -> (f64, f64) {
    let object_from_part = obs.world_from_object.inverse() * obs.world_from_part;
    (0..720)
        .map(|k| {
            let turn = Isometry3::rotation(Vector3::new(0.0, 0.0, (k as f64 * 0.5).to_radians()));
            let f = obs.world_from_object * turn * object_from_part;
            (
                translation_error(g, &f) * 1e3,
                grasp_rotation_error(g, &f).to_degrees(),
            )
        })
        .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a })
}

/// Draws the observed cloud, the fitted local surface and the transferred (and true) grasp of
/// one object into `figures/name`, and lists it in `figure_names` with `caption`.
fn write_grasp_figure(
    model: &PartModel,
    best: &grasp_transfer::Grasp,
    obs: &Observation,
    figures: &Path,
    name: String,
    caption: String,
    figure_names: &mut Vec<(String, String)>,
) -> crate::Result<()> {
    let (v, _) = grasp_transfer::transfer_local_surface(model, best, 24, 0.035).unwrap_or_default();
    let surf: Vec<Point3<f64>> = v.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect();
    let png = scene_png(
        &obs.cloud,
        &surf,
        &[best.world_from_gripper],
        &[obs.world_from_part],
    )?;
    nf_io::write_atomic(&figures.join(&name), &png)?;
    figure_names.push((name, caption));
    Ok(())
}

/// Transfers `model`'s grasp onto held-out objects of each of its part's test categories,
/// observed by `protocol`, writes the first object's figure of each category into `figures`
/// (adding `(file, caption)` to `figure_names`) and returns the errors; the baselines of
/// `baselines` run on the same objects from the same candidate; with a `physics` checker, also
/// simulates each best grasp of the local method on the objects it covers.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    part: Part,
    model: &PartModel,
    baselines: &PartBaselines,
    size: Size,
    protocol: &ViewProtocol,
    transfer: &grasp_transfer::TransferConfig,
    seed: u64,
    figures: &Path,
    figure_names: &mut Vec<(String, String)>,
    mut physics: Option<&mut super::physics::PhysicsChecker>,
    progress: Progress,
) -> crate::Result<Vec<ObjectResult>> {
    let n_obj = objects_per_category(size);
    let mut cfg = transfer.clone();
    cfg.filter_collisions = false;
    cfg.mesh_resolution = 0;
    let mut out = Vec::new();
    for (ci, cat) in part.test_categories().into_iter().enumerate() {
        // Test streams never share a seed with training (`training_objects` uses `seed`).
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed.wrapping_add(1_000 + 100 * ci as u64 + 10 * part as u64),
        );
        for k in 0..n_obj {
            let obj = sdf_data::generate(cat, &mut rng);
            let obs = observe(&obj, part.kind(), protocol, &mut rng)
                .with_context(|| format!("rendering a {}", cat.name()))?;
            if let Some(c) = physics.as_deref_mut()
                && c.covers(k)
            {
                c.check_truth(part, &obs)?;
            }
            let candidate = perturb(&obs.world_from_part, &mut rng, 10.0, 0.01);
            let mut settings = vec![("candidate ±10°, ±1 cm".to_string(), vec![candidate])];
            if k == 0 {
                // The automatic search on the first object of every category.
                settings.push(("automatic search".to_string(), Vec::new()));
            }
            if !baselines.runs(Method::Local) {
                settings.clear();
            }
            out.extend(baselines.run_baselines(
                part,
                cat.name(),
                k,
                &obs,
                &candidate,
                &cfg,
                physics.as_deref_mut(),
                progress,
            )?);
            for (setting, cands) in settings {
                let start = Instant::now();
                let r = match grasp_transfer::transfer(model, &obs.cloud, &cands, &cfg) {
                    Ok(r) => r,
                    Err(e) => {
                        progress(&format!(
                            "  {} {} #{k}: transfer failed: {e}",
                            part.name(),
                            cat.name()
                        ));
                        continue;
                    }
                };
                let secs = start.elapsed().as_secs_f64();
                let Some(best) = r.grasps.first() else {
                    continue;
                };
                let g = best.world_from_gripper;
                let te = translation_error(&g, &obs.world_from_part) * 1e3;
                let re = grasp_rotation_error(&g, &obs.world_from_part).to_degrees();
                let collision_free = best.colliding_points == Some(0);
                let label = format!("{} model on a {} ({setting})", part.name(), cat.name());
                let keep = ci == 0 && k == 0 && !cands.is_empty();
                let phys = super::physics::simulate_covered(
                    physics.as_deref_mut(),
                    k,
                    &obs,
                    &g,
                    &label,
                    keep,
                )?;
                if k == 0 {
                    let caption = format!(
                        "{} model on a {} ({setting}): {te:.1} mm, {re:.1}°",
                        part.name(),
                        cat.name()
                    );
                    let name = format!(
                        "grasp_{}_{}_{}.png",
                        part.name(),
                        cat.name(),
                        if cands.is_empty() { "auto" } else { "cand" }
                    );
                    write_grasp_figure(model, best, &obs, figures, name, caption, figure_names)?;
                }
                progress(&format!(
                    "  {} {:<8} #{k} {setting:<22} {te:7.1} mm {re:6.1}°  {} pts  {secs:.1} s{}",
                    part.name(),
                    cat.name(),
                    obs.cloud.len(),
                    phys.as_ref()
                        .map_or(String::new(), |p| format!("  physics: {}", p.outcome))
                ));
                if part == Part::Rim && cands.is_empty() {
                    // The rim is one of a body of revolution's equivalent rim frames: also
                    // measure against the nearest of them.
                    let (st, sr) = nearest_rim_error(&g, &obs);
                    let name = "automatic search, nearest rim point".to_string();
                    progress(&format!(
                        "  {} {:<8} #{k} {name:<22} {st:7.1} mm {sr:6.1}°",
                        part.name(),
                        cat.name()
                    ));
                    out.push(ObjectResult {
                        category: cat.name().to_string(),
                        setting: name,
                        method: local_name(),
                        translation_mm: st,
                        rotation_deg: sr,
                        success: st <= SUCCESS_MM && sr <= SUCCESS_DEG,
                        collision_free,
                        seconds: secs,
                        points: obs.cloud.len(),
                        fit_loss: best.fit_loss,
                        physics: phys.clone(),
                    });
                }
                out.push(ObjectResult {
                    category: cat.name().to_string(),
                    setting,
                    method: local_name(),
                    translation_mm: te,
                    rotation_deg: re,
                    success: te <= SUCCESS_MM && re <= SUCCESS_DEG,
                    collision_free,
                    seconds: secs,
                    points: obs.cloud.len(),
                    fit_loss: best.fit_loss,
                    physics: phys,
                });
            }
        }
    }
    Ok(out)
}

/// The whole-object self-alignment experiment at `size`: its configuration, categories and seeds.
pub fn alignment_plan(
    size: Size,
    seed: u64,
) -> (
    grasp_transfer::alignment::AlignmentConfig,
    Vec<sdf_data::Category>,
    Vec<u64>,
) {
    use grasp_transfer::alignment::AlignmentConfig;
    use sdf_data::Category;
    let (mut cfg, cats, seeds) = match size {
        Size::Smoke => (AlignmentConfig::smoke(), vec![Category::Mug], vec![10]),
        Size::Quick => (
            AlignmentConfig::quick(),
            vec![Category::Mug],
            vec![10, 20, 30],
        ),
        Size::Full => (
            AlignmentConfig::full(),
            vec![
                Category::Mug,
                Category::Kettle,
                Category::Bowl,
                Category::Bottle,
            ],
            vec![10, 20, 30, 40, 50],
        ),
    };
    cfg.train.seed = seed;
    (cfg, cats, seeds.into_iter().map(|s| s + seed).collect())
}

/// One self-alignment run, reporting a progress line every tenth of its epochs.
pub fn run_alignment(
    category: sdf_data::Category,
    cfg: &grasp_transfer::alignment::AlignmentConfig,
    seed: u64,
    progress: Progress,
) -> crate::Result<grasp_transfer::alignment::AlignmentResult> {
    let epochs = cfg.train.epochs;
    let every = (epochs / 10).max(1);
    grasp_transfer::alignment::self_alignment_with_progress(category, cfg, seed, &mut |s| {
        if (s.epoch + 1) % every == 0 || s.epoch + 1 == epochs {
            progress(&format!(
                "  self-alignment {} seed {seed} epoch {}/{epochs}: loss {:.3} (sdf {:.3}), {:.2} s/epoch",
                category.name(),
                s.epoch + 1,
                s.loss,
                s.sdf,
                s.seconds
            ));
        }
        true
    })
    .with_context(|| format!("self-alignment on {}", category.name()))
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = mean(v);
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// The settings of one evaluation.
#[derive(Clone, Debug)]
pub struct EvalSettings {
    /// Size of the transfer evaluation (objects per category, fit configuration, views).
    pub size: Size,
    /// Size of the whole-object self-alignment experiment.
    pub alignment: Size,
    /// Seed of every random choice.
    pub seed: u64,
    /// The code version recorded in the report.
    pub commit: String,
    /// The physics check of every evaluated grasp (`--physics`); `None`: geometric success only.
    pub physics: Option<super::physics::PhysicsSettings>,
    /// The methods to run ([`Method::ALL`] in the reproduction).
    pub methods: Vec<Method>,
    /// A user's configuration (`--config`): the fit configuration it gives (its `[transfer]`
    /// keys over the size's preset) and the record of the file that the report embeds.
    /// `None`: the size's preset ([`transfer_config`]).
    pub user_config: Option<UserConfig>,
}

/// A user's configuration file read over the grasp-transfer preset (`--config`).
#[derive(Clone, Debug)]
pub struct UserConfig {
    /// The fit configuration it gives.
    pub transfer: grasp_transfer::TransferConfig,
    /// The file's record ([`crate::config::record`]), embedded in `results.json`.
    pub record: serde_json::Value,
    /// The file's name as given, for the report's text.
    pub file: String,
}

impl EvalSettings {
    /// The fit configuration of the evaluation: the user's, or the size's preset with `seed`.
    pub fn transfer_config(&self) -> grasp_transfer::TransferConfig {
        match &self.user_config {
            Some(u) => u.transfer.clone(),
            None => transfer_config(self.size, self.seed),
        }
    }
}

/// Runs the evaluation for every `(part, model, seconds this run spent training it)` and writes
/// `REPORT.md`, `results.json` and `figures/` into `out`; returns the report's path and a
/// one-line summary. `whole` holds the whole-object models of the parts (same tuple), needed
/// when `settings.methods` holds [`Method::Whole`].
pub fn run_and_report(
    models: &[(Part, PartModel, f64)],
    whole: &[(Part, PartModel, f64)],
    settings: &EvalSettings,
    out: &Path,
    progress: Progress,
) -> crate::Result<Outcome> {
    let (preset, alignment_preset, seed) = (settings.size, settings.alignment, settings.seed);
    let protocol = ViewProtocol::for_size(preset);
    let figures = out.join("figures");
    std::fs::create_dir_all(&figures).map_err(|e| crate::Error::io("creating", &figures, e))?;
    let mut fig_list: Vec<(String, String)> = Vec::new();
    crate::figure::write_files(&figures, &plot::loss_curves(models).files("loss_curves")?)?;
    let mut checker = match &settings.physics {
        Some(p) => Some(super::physics::PhysicsChecker::new(p.clone(), seed)?),
        None => None,
    };
    let mut all = Vec::new();
    for (part, model, _) in models {
        progress(&format!("== evaluating the {} model", part.name()));
        let whole_model = whole.iter().find(|(p, _, _)| p == part).map(|(_, m, _)| m);
        let baselines = PartBaselines::new(*part, model, &settings.methods, whole_model, seed)?;
        let r = evaluate(
            *part,
            model,
            &baselines,
            preset,
            &protocol,
            &settings.transfer_config(),
            seed,
            &figures,
            &mut fig_list,
            checker.as_mut(),
            progress,
        )?;
        all.push((*part, r));
    }
    let (acfg, acats, aseeds) = alignment_plan(alignment_preset, seed);
    let alignment = run_alignments(&acfg, &acats, &aseeds, progress)?;
    let commit = &settings.commit;
    let mut md = String::new();
    training_section(&mut md, preset, seed, commit, models);
    if let Some(u) = &settings.user_config {
        let text = u.record["toml"].as_str().unwrap_or_default();
        let _ = writeln!(
            md,
            "The fit configuration is the preset's with the user's file `{}` (FNV-1a `{:016x}`; its text is in `results.json`, `config_file`) read over it.\n",
            u.file,
            crate::config::fnv1a64(text)
        );
    }
    let totals = transfer_section(&mut md, preset, &protocol, &all);
    if let Some(c) = &checker {
        super::physics::physics_section(&mut md, c, &all);
        c.write_figures(&figures, &mut fig_list)?;
    }
    methods_section(&mut md, &all, &settings.methods);
    alignment_section(
        &mut md,
        preset,
        alignment_preset,
        &acfg,
        &acats,
        &aseeds,
        &alignment,
    );
    closing_sections(
        &mut md,
        &fig_list,
        settings.physics.is_some(),
        preset,
        alignment_preset,
        &acfg,
        acats.len(),
        aseeds.len(),
    );
    let json = serde_json::json!({
        "preset": preset,
        "seed": seed,
        "commit": commit,
        "preset_file": crate::config::record(&preset_file(preset), preset_name(preset).text()),
        "alignment_preset_file": crate::config::record(&preset_file(alignment_preset), preset_name(alignment_preset).text()),
        "methods": settings.methods,
        "whole_object_training": whole.iter().map(|(p, m, s)| serde_json::json!({
            "part": p.name(),
            "config": m.train_config,
            "epochs_done": m.epochs_done,
            "seconds": s,
            "training_seconds": training_seconds(m),
        })).collect::<Vec<_>>(),
        "training": models.iter().map(|(p, m, s)| serde_json::json!({
            "part": p.name(),
            "config": m.train_config,
            "epochs_done": m.epochs_done,
            "seconds": s,
            "training_seconds": training_seconds(m),
            "history": m.history,
            "runs": m.runs,
            "canonical_from_grasp": rows(&m.canonical_from_grasp().map(|g| g.to_homogeneous()).unwrap_or_else(|_| nalgebra::Matrix4::identity())),
        })).collect::<Vec<_>>(),
        "transfer_config": settings.transfer_config(),
        "config_file": settings.user_config.as_ref().map(|u| &u.record),
        "physics": settings.physics,
        "view_protocol": protocol,
        "alignment_preset": alignment_preset,
        "alignment_config": acfg,
        "alignment": alignment,
        "results": all.iter().map(|(p, r)| serde_json::json!({"part": p.name(), "objects": r})).collect::<Vec<_>>(),
    });
    nf_io::write_atomic(
        &out.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let report = out.join("REPORT.md");
    nf_io::write_atomic(&report, md.as_bytes())?;
    let (succ, n): (usize, usize) = totals
        .iter()
        .fold((0, 0), |acc, t| (acc.0 + t.0, acc.1 + t.1));
    let mut summary = format!(
        "local success {} objects (≤{SUCCESS_MM} mm, ≤{SUCCESS_DEG}°, one perturbed candidate)",
        rate_cell(succ, n)
    );
    if checker.is_some() {
        let sim: Vec<_> = all
            .iter()
            .flat_map(|(_, r)| r.iter())
            .filter(|r| r.setting.starts_with("candidate"))
            .filter_map(|r| r.physics.as_ref())
            .collect();
        let ok = sim.iter().filter(|p| p.success).count();
        let _ = write!(summary, "; physics success {ok}/{} of them", sim.len());
    }
    Ok(Outcome {
        report,
        summary,
        results: json,
    })
}

/// Runs the self-alignment experiment for every category of `cats` and seed of `seeds`.
fn run_alignments(
    acfg: &grasp_transfer::alignment::AlignmentConfig,
    cats: &[sdf_data::Category],
    seeds: &[u64],
    progress: Progress,
) -> crate::Result<Vec<grasp_transfer::alignment::AlignmentResult>> {
    let mut alignment = Vec::new();
    for cat in cats {
        for &s in seeds {
            progress(&format!("== self-alignment: {} seed {s}", cat.name()));
            let r = run_alignment(*cat, acfg, s, progress)?;
            progress(&format!(
                "  chamfer before {:.5}, after {:.5} ({:.0} s)",
                mean(&r.chamfer_before),
                mean(&r.chamfer_after),
                r.seconds
            ));
            alignment.push(r);
        }
    }
    Ok(alignment)
}

/// The report's title and its training section (table, who trained which epochs, loss curves).
fn training_section(
    md: &mut String,
    preset: Size,
    seed: u64,
    commit: &str,
    models: &[(Part, PartModel, f64)],
) {
    let _ = writeln!(md, "# Grasp transfer (method A): reproduction report\n");
    let _ = writeln!(
        md,
        "Preset **{preset:?}** (`{}`, FNV-1a `{:016x}`; its text is in `results.json`), seed {seed}, commit `{commit}`.",
        preset_file(preset),
        crate::config::fnv1a64(preset_name(preset).text())
    );
    let _ = writeln!(
        md,
        "Every number below was produced by this run (`results.json` holds the raw values).\n"
    );
    let _ = writeln!(md, "## Training\n");
    let _ = writeln!(
        md,
        "| part | instances | epochs | batch | samples/instance | model (latent / hidden / hyper) | final loss | final SDF term | mean pose angle vs. instance 0 (deg) | training s (sum of epochs) | this run s |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for (part, m, secs) in models {
        let c = &m.train_config;
        let last = m.history.last();
        let spread = grasp_transfer::pose_spread(m)
            .map(f64::to_degrees)
            .unwrap_or(f64::NAN);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} / {} / {} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} |",
            part.name(),
            c.instances,
            m.epochs_done,
            c.batch_size,
            c.samples_per_instance,
            c.model.latent_dim,
            c.model.hidden,
            c.model.hyper_hidden,
            last.map(|s| s.loss).unwrap_or(f64::NAN),
            last.map(|s| s.sdf).unwrap_or(f64::NAN),
            spread,
            training_seconds(m),
            secs
        );
    }
    let _ = writeln!(md, "\nWho trained which epochs:\n");
    for (part, m, _) in models {
        // Epochs trained before the record existed are named as such, not left out.
        let mut stretches = Vec::new();
        let first = m.runs.first().map_or(m.epochs_done, |r| r.first_epoch);
        if first > 0 {
            stretches.push(format!(
                "epochs 0–{first} not recorded (trained before the record existed)"
            ));
        }
        stretches.extend(m.runs.iter().map(|r| {
            format!(
                "epochs {}–{} by {}",
                r.first_epoch,
                r.first_epoch + r.epochs,
                r.label
            )
        }));
        let runs = stretches.join("; ");
        let _ = writeln!(md, "- {}: {runs}", part.name());
    }
    let _ = writeln!(
        md,
        "\n![loss curves](figures/loss_curves.svg)\n\nTotal training loss per epoch (log scale; data: [figures/loss_curves.csv](figures/loss_curves.csv)). *Training s* is the sum of the recorded epoch times over every run that trained the model (a model resumed from a checkpoint counts its earlier segments; dataset building is not included); *this run s* is this command's time for the part (near 0 when a finished model was loaded).\n"
    );
}

/// The report's transfer section; returns `(successes, objects)` of each candidate row.
fn transfer_section(
    md: &mut String,
    preset: Size,
    protocol: &ViewProtocol,
    all: &[(Part, Vec<ObjectResult>)],
) -> Vec<(usize, usize)> {
    let _ = writeln!(md, "## Transfer onto partial views of unseen objects\n");
    let (n_obj, res) = (objects_per_category(preset), protocol.resolution);
    let _ = writeln!(
        md,
        "{n_obj} object(s) per category, {} depth views ({res}×{res} px, {}° vertical field of view, {} mm noise), points at z ≤ {} mm removed (the view protocol, `view_protocol` in `results.json`).",
        protocol.views,
        protocol.fov_y_deg,
        protocol.noise_sigma_m * 1e3,
        protocol.remove_below_m * 1e3
    );
    let _ = writeln!(
        md,
        "Ground truth: the part frame known from generation. Rotation error modulo the gripper's 180° symmetry about its approach axis."
    );
    let _ = writeln!(
        md,
        "Success: ≤ {SUCCESS_MM} mm and ≤ {SUCCESS_DEG}°. Collision-free: the open Panda hand (box model) at the best grasp contains no observed point."
    );
    let _ = writeln!(
        md,
        "Setting *candidate*: one candidate frame, the true part frame perturbed by 10° and 1 cm (as the official real-data demo, which supplies one candidate frame); *automatic search*: no candidate (beyond the official code).\n"
    );
    let _ = writeln!(
        md,
        "Baseline: returning the candidate frame unchanged has exactly 10 mm and 10° error by construction; the column *better than candidate* counts objects where the transferred grasp beats it on both errors.\nFor rims, the ground truth is one point of a rotationally symmetric rim, so the automatic search is measured against a point it has no reason to prefer; the row *automatic search, nearest rim point* measures the same grasp against the nearest equivalent frame (the true frame turned about the object's vertical axis, 0.5° steps).\nThe automatic search (beyond the official code) orients its hypotheses by the cloud's normal at farthest-point-sampled centres (approach along the inward normal, rolls about it) and ranks hypotheses whose local ball holds under 2 % or over 50 % of the cloud last.\n\n| part | category | setting | n | translation error mm (median / mean) | rotation error deg (median / mean) | success | better than candidate | collision-free | s/object |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    let mut totals = Vec::new();
    for (part, res) in all {
        let mut keys: Vec<(String, String)> = Vec::new();
        for r in res {
            let k = (r.category.clone(), r.setting.clone());
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for (cat, setting) in keys {
            let sel: Vec<&ObjectResult> = res
                .iter()
                .filter(|r| r.category == cat && r.setting == setting)
                .filter(|r| r.method == Method::Local.name())
                .collect();
            if sel.is_empty() {
                continue;
            }
            let t: Vec<f64> = sel.iter().map(|r| r.translation_mm).collect();
            let a: Vec<f64> = sel.iter().map(|r| r.rotation_deg).collect();
            let succ = sel.iter().filter(|r| r.success).count();
            let free = sel.iter().filter(|r| r.collision_free).count();
            let better = if setting.starts_with("candidate") {
                let b = sel
                    .iter()
                    .filter(|r| r.translation_mm < 10.0 && r.rotation_deg < 10.0)
                    .count();
                format!("{b}/{}", sel.len())
            } else {
                "–".to_string()
            };
            let secs = mean(&sel.iter().map(|r| r.seconds).collect::<Vec<_>>());
            let _ = writeln!(
                md,
                "| {} | {cat} | {setting} | {} | {:.1} / {:.1} | {:.1} / {:.1} | {} | {better} | {free}/{} | {secs:.1} |",
                part.name(),
                sel.len(),
                median(&t),
                mean(&t),
                median(&a),
                mean(&a),
                rate_cell(succ, sel.len()),
                sel.len()
            );
            if setting.starts_with("candidate") {
                totals.push((succ, sel.len()));
            }
        }
    }
    totals
}

/// The report's self-alignment section.
fn alignment_section(
    md: &mut String,
    preset: Size,
    alignment_preset: Size,
    acfg: &grasp_transfer::alignment::AlignmentConfig,
    acats: &[sdf_data::Category],
    aseeds: &[u64],
    alignment: &[grasp_transfer::alignment::AlignmentResult],
) {
    let _ = writeln!(md, "\n## Self-alignment of whole objects\n");
    if alignment_preset != preset {
        let _ = writeln!(
            md,
            "**This experiment ran at preset {alignment_preset:?}, not at the report's preset {preset:?}** (`--alignment`).\n"
        );
    }
    let _ = writeln!(
        md,
        "{} objects per run, each moved by a random rotation up to {}° and shift up to {} (unit-sphere units); one model with learned poses (no scale), {} epochs, latent {}.",
        acfg.train.instances,
        acfg.max_angle_deg,
        acfg.max_shift,
        acfg.train.epochs,
        acfg.train.model.latent_dim
    );
    let _ = writeln!(
        md,
        "Chamfer distance (mean squared nearest-neighbour distance both ways, unit-sphere units, {} points a side) to the clean objects, per-run mean over instances 1..n, then mean ± std over seeds {:?}.\n",
        acfg.chamfer_points, aseeds
    );
    let _ = writeln!(
        md,
        "| category | pre-alignment | after learned alignment | runs | s/run |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for cat in acats {
        let runs: Vec<&grasp_transfer::alignment::AlignmentResult> = alignment
            .iter()
            .filter(|r| r.category == cat.name())
            .collect();
        let (b, bs) = mean_std(
            &runs
                .iter()
                .map(|r| mean(&r.chamfer_before))
                .collect::<Vec<_>>(),
        );
        let (a, as_) = mean_std(
            &runs
                .iter()
                .map(|r| mean(&r.chamfer_after))
                .collect::<Vec<_>>(),
        );
        let secs = mean(&runs.iter().map(|r| r.seconds).collect::<Vec<_>>());
        let _ = writeln!(
            md,
            "| {} | {b:.5} ± {bs:.5} | {a:.5} ± {as_:.5} | {} | {secs:.0} |",
            cat.name(),
            runs.len()
        );
    }
}

/// The report's figure list and its "not done" section.
fn closing_sections(
    md: &mut String,
    fig_list: &[(String, String)],
    physics: bool,
    preset: Size,
    alignment_preset: Size,
    acfg: &grasp_transfer::alignment::AlignmentConfig,
    categories: usize,
    seeds: usize,
) {
    let _ = writeln!(md, "\n## Figures\n");
    let _ = writeln!(
        md,
        "Grey: observed cloud (darker is nearer); blue: vertices of the reconstructed local surface of the best hypothesis (level 0.035, as the official notebook); red boxes: the open hand at the best grasp; RGB axes: the ground-truth part frame (x red = approach, z blue = closing direction).\n"
    );
    for (name, caption) in fig_list {
        let _ = writeln!(md, "![{caption}](figures/{name})\n\n{caption}\n");
    }
    let _ = writeln!(md, "## Not done in this run\n");
    if alignment_preset != Size::Full {
        let _ = writeln!(
            md,
            "- The whole-object self-alignment experiment ran at preset {alignment_preset:?}: {} objects, {} epochs, {} categories × {} seeds, where the paper has 64 objects, 2000 epochs, 4 categories × 5 seeds.",
            acfg.train.instances, acfg.train.epochs, categories, seeds
        );
    }
    if !physics {
        let _ = writeln!(
            md,
            "- No grasp-success simulation (the paper's physics evaluation; `--physics`); success here is the geometric threshold above."
        );
    }
    if preset != Size::Full {
        let _ = writeln!(
            md,
            "- Preset {preset:?} uses a narrower model, fewer instances and epochs than the paper (see the training table); accuracy is lower than the full configuration's."
        );
    }
    let _ = writeln!(
        md,
        "\nCross-category rows are the honest outcome of this run; where they are weak the usual causes are a local surface that differs in size or curvature from the training part (a kettle handle vs. a mug handle) and partial views that miss the part."
    );
}

/// Sum of the recorded epoch times of a model, over every run that trained it.
fn training_seconds(m: &PartModel) -> f64 {
    m.history.iter().map(|s| s.seconds).sum()
}

/// The `grasp-transfer` preset of a size.
pub fn preset_name(size: Size) -> grasp_transfer::presets::PresetName {
    use grasp_transfer::presets::PresetName;
    match size {
        Size::Smoke => PresetName::Smoke,
        Size::Quick => PresetName::Quick,
        Size::Full => PresetName::Full,
    }
}

/// The repository path of the preset file of a size.
pub fn preset_file(size: Size) -> String {
    format!(
        "crates/grasp-transfer/presets/{}.toml",
        preset_name(size).name()
    )
}
