//! The issue-13 experiment on mugs of a construction of its own (`tests/support/cad_mug.rs`: a
//! revolved tapered profile and a torus-segment handle, written as OBJ like a CAD export; not
//! `sdf-data`'s procedural categories).
//!
//! `cargo run --release -p grasp-transfer --example own_mugs -- make DIR` writes
//! `DIR/meshes/mug_00.obj … mug_07.obj` (the training category), `DIR/demo.json` (the handle
//! grasp on `mug_00.obj`, grasp-file format), and six scenes of one unseen mug (seed 100): each
//! placed with a random yaw and shift on the table plane, seen by three depth cameras 120° apart
//! (±0.3 rad, 0.45 m out, 0.35 m up, 96 × 96 pixels, 50°, 1 mm noise; points at z ≤ 2 mm
//! removed), merged into `DIR/scenes/scene_<k>.pcd`, with the true handle frames in
//! `DIR/scenes/truth.json` and a rough detection of each, the true frame moved 1 cm and turned
//! 10° (seeded by the scene), in `DIR/scenes/cand_<k>.json` (`transfer --candidates`); `--rotate` instead turns each training mesh by a random rotation
//! (the `--align` measurement).
//!
//! `… -- score DIR [TAG]` reads `DIR/scenes/grasps_<k>.json` (`grasps_<TAG>_<k>.json` with a
//! tag; what `cargo xtask transfer` wrote) and
//! prints, per scene, the best grasp's distance and angle (modulo the gripper's 180° symmetry)
//! from the true handle frame; success is ≤ 10 mm and ≤ 15°.
//!
//! `… -- probe DIR [TOML…]` (a diagnostic of the automatic search) loads `DIR/model`, runs the
//! automatic search of the quick preset (with the `[transfer]` keys given as TOML lines over it,
//! e.g. `'search_centres = 32'`) on every scene and prints per scene: how far the nearest search
//! centre lies from the true handle frame and the smallest approach-axis angle among the base
//! frames within 15 mm of it (coverage), the best grasp's errors and fit loss, and the returned
//! grasp nearest the truth with its rank (selection), and the query's wall time.

#[path = "../tests/support/cad_mug.rs"]
mod cad_mug;

use std::path::Path;

use cad_mug::CadMug;
use grasp_transfer::frames::{grasp_rotation_error, translation_error};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdf_data::{DepthCamera, DepthNoise, Intrinsics, PointCloud, Scene};

const TRAIN_SEEDS: std::ops::Range<u64> = 0..8;
const UNSEEN_SEED: u64 = 100;
const SCENES: usize = 6;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("make") if args.len() >= 2 => {
            make(Path::new(&args[1]), args.iter().any(|a| a == "--rotate"))
        }
        Some("score") if (2..=3).contains(&args.len()) => {
            score(Path::new(&args[1]), args.get(2).map(String::as_str))
        }
        Some("probe") if args.len() >= 2 => probe(Path::new(&args[1]), &args[2..]),
        _ => Err(
            "usage: own_mugs make DIR [--rotate] | own_mugs score DIR [TAG] | own_mugs probe DIR [TOML…]"
                .into(),
        ),
    }
}

fn make(dir: &Path, rotate: bool) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir.join("meshes"))?;
    std::fs::create_dir_all(dir.join("scenes"))?;
    let mut rot_rng = ChaCha8Rng::seed_from_u64(77);
    let mut moved = Vec::new();
    for s in TRAIN_SEEDS {
        let name = format!("mug_{s:02}.obj");
        let mug = CadMug::sample(s);
        let mut text = mug.obj(&name);
        if rotate && s != TRAIN_SEEDS.start {
            // Uniformly random rotation about the bounding-box centre (the demonstration's mesh
            // stays as it is: the grasp is given in its frame).
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                gauss(&mut rot_rng),
                gauss(&mut rot_rng),
                gauss(&mut rot_rng),
                gauss(&mut rot_rng),
            ));
            let mut mesh = sdf_data::read_mesh_bytes(
                text.as_bytes(),
                sdf_data::MeshFormat::Obj,
                Path::new(&name),
            )?;
            let (lo, hi) = mesh.bounding_box().ok_or("empty mesh")?;
            let c = nalgebra::center(&lo, &hi).coords;
            let m = Isometry3::from_parts(c.into(), q)
                * Isometry3::from_parts((-c).into(), UnitQuaternion::identity());
            mesh = mesh.transformed(&m);
            text = String::from_utf8(obj_bytes(&mesh))?;
            moved.push((name.clone(), q.angle().to_degrees()));
        }
        std::fs::write(dir.join("meshes").join(&name), text)?;
    }
    let mut demo =
        robot_io::Grasp::from_pose(&CadMug::sample(TRAIN_SEEDS.start).handle_frame(), 0.02);
    demo.mesh = Some(format!("mug_{:02}.obj", TRAIN_SEEDS.start));
    robot_io::write_grasp_file(
        &dir.join("demo.json"),
        &robot_io::GraspFile::new("object", vec![demo]),
    )?;

    let unseen = CadMug::sample(UNSEEN_SEED);
    std::fs::write(dir.join("scenes/unseen.obj"), unseen.obj("unseen"))?;
    let mesh = sdf_data::read_mesh(&dir.join("scenes/unseen.obj"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut truths = Vec::new();
    for k in 0..SCENES {
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let (dx, dy) = (rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
        let world_from_object =
            Isometry3::new(Vector3::new(dx, dy, 0.0), Vector3::new(0.0, 0.0, yaw));
        let scene = Scene::new(&[mesh.transformed(&world_from_object)])?;
        let intr = Intrinsics::from_fov_y(50f64.to_radians(), 96, 96)?;
        let centre = world_from_object * Point3::new(0.0, 0.0, 0.05);
        let noise = DepthNoise {
            sigma: 0.001,
            dropout: 0.0,
        };
        let mut points = Vec::new();
        for v in 0..3 {
            let az = v as f64 * 2.0 * std::f64::consts::PI / 3.0 + rng.random_range(-0.3..0.3);
            let eye = centre + Vector3::new(0.45 * az.cos(), 0.45 * az.sin(), 0.35);
            let cam = DepthCamera::look_at(eye, centre, Vector3::z(), intr)?;
            let view = scene.partial_view(&cam, &noise, &mut rng)?;
            points.extend(view.points.into_iter().filter(|p| p.z > 0.002));
        }
        sdf_data::write_cloud(
            &dir.join(format!("scenes/scene_{k}.pcd")),
            &PointCloud::from_points(points.clone()),
        )?;
        let truth = world_from_object * unseen.handle_frame();
        truths.push(robot_io::Grasp::from_pose(&truth, 0.02));
        // A rough detection to start from: the true frame moved 1 cm and turned 10° (seeded by
        // the scene, the candidate of `probe --candidate`).
        let cand = grasp_transfer::frames::perturb(
            &truth,
            &mut ChaCha8Rng::seed_from_u64(k as u64),
            10.0,
            0.01,
        );
        robot_io::write_grasp_file(
            &dir.join(format!("scenes/cand_{k}.json")),
            &robot_io::GraspFile::new("world", vec![robot_io::Grasp::from_pose(&cand, 0.02)]),
        )?;
        println!(
            "scene {k}: {} points, yaw {:.1}°",
            points.len(),
            yaw.to_degrees()
        );
    }
    robot_io::write_grasp_file(
        &dir.join("scenes/truth.json"),
        &robot_io::GraspFile::new("world", truths),
    )?;
    for (name, deg) in moved {
        println!("{name} turned by {deg:.1}°");
    }
    Ok(())
}

fn score(dir: &Path, tag: Option<&str>) -> Result<(), Box<dyn std::error::Error>> {
    let truth = robot_io::read_grasp_file(&dir.join("scenes/truth.json"))?;
    let mut ok = 0;
    println!("| scene | translation error mm | rotation error ° | fit loss | success |");
    println!("|---|---|---|---|---|");
    for (k, t) in truth.grasps.iter().enumerate() {
        let name = match tag {
            Some(t) => format!("scenes/grasps_{t}_{k}.json"),
            None => format!("scenes/grasps_{k}.json"),
        };
        let file = robot_io::read_grasp_file(&dir.join(name))?;
        let Some(best) = file.grasps.first() else {
            println!("| {k} | no grasp | | | no |");
            continue;
        };
        let (g, t) = (best.pose(), t.pose());
        let (te, re) = (translation_error(&g, &t), grasp_rotation_error(&g, &t));
        let success = te <= 0.010 && re <= 15f64.to_radians();
        ok += usize::from(success);
        println!(
            "| {k} | {:.1} | {:.1} | {:.2} | {} |",
            te * 1e3,
            re.to_degrees(),
            best.fit_loss.unwrap_or(f64::NAN),
            if success { "yes" } else { "no" }
        );
    }
    println!(
        "handle grasped (≤ 10 mm, ≤ 15°) in {ok} of {} scenes",
        truth.grasps.len()
    );
    Ok(())
}

fn probe(dir: &Path, overrides: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    use grasp_transfer::{TransferConfig, load_model, search_frames, transfer};
    let model = load_model(&dir.join("model"), &candle_core::Device::Cpu)?;
    let mut value = toml::Value::try_from(TransferConfig::quick())?;
    let candidate = overrides.iter().any(|o| o == "--candidate");
    let overrides: Vec<String> = overrides
        .iter()
        .filter(|o| *o != "--candidate")
        .cloned()
        .collect();
    let extra: toml::Table = overrides.join("\n").parse()?;
    if let Some(table) = value.as_table_mut() {
        table.extend(extra);
    }
    let mut cfg: TransferConfig = value.try_into()?;
    cfg.radius = model.train_config.radius;
    println!("overrides: {overrides:?}");
    let truth = robot_io::read_grasp_file(&dir.join("scenes/truth.json"))?;
    let mut ok = 0;
    for (k, t) in truth.grasps.iter().enumerate() {
        let t = t.pose();
        let cloud = sdf_data::read_cloud(&dir.join(format!("scenes/scene_{k}.pcd")))?.points;
        let frames = search_frames(&cloud, &cfg)?;
        let nearest = frames
            .iter()
            .map(|f| translation_error(f, &t))
            .fold(f64::INFINITY, f64::min);
        let axis = frames
            .iter()
            .filter(|f| translation_error(f, &t) < 0.015)
            .map(|f| (f.rotation * Vector3::x()).angle(&(t.rotation * Vector3::x())))
            .fold(f64::INFINITY, f64::min);
        let start = std::time::Instant::now();
        let cands = if candidate {
            let mut rng = ChaCha8Rng::seed_from_u64(k as u64);
            vec![grasp_transfer::frames::perturb(&t, &mut rng, 10.0, 0.01)]
        } else {
            Vec::new()
        };
        let r = transfer(&model, &cloud, &cands, &cfg)?;
        let secs = start.elapsed().as_secs_f64();
        let err = |g: &grasp_transfer::Grasp| {
            (
                translation_error(&g.world_from_gripper, &t) * 1e3,
                grasp_rotation_error(&g.world_from_gripper, &t).to_degrees(),
            )
        };
        let near = r
            .grasps
            .iter()
            .enumerate()
            .min_by(|a, b| err(a.1).0.total_cmp(&err(b.1).0));
        let best = r.grasps.first().map(|g| (err(g), g.fit_loss));
        if let Some(((mm, deg), _)) = best {
            ok += usize::from(mm <= 10.0 && deg <= 15.0);
        }
        println!(
            "scene {k}: {} pts, {} frames, nearest centre {:.1} mm, axis within 15 mm {:.1}°; \
             best {}; nearest returned {}; {} hyps, {:.1} s",
            cloud.len(),
            frames.len(),
            nearest * 1e3,
            axis.to_degrees(),
            best.map_or("none".into(), |((mm, deg), l)| format!(
                "{mm:.1} mm {deg:.1}° loss {l:.2}"
            )),
            near.map_or("none".into(), |(i, g)| format!(
                "#{i} {:.1} mm {:.1}° loss {:.2}",
                err(g).0,
                err(g).1,
                g.fit_loss
            )),
            r.hypotheses,
            secs
        );
    }
    println!(
        "handle grasped (≤ 10 mm, ≤ 15°) in {ok} of {}",
        truth.grasps.len()
    );
    Ok(())
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

fn obj_bytes(mesh: &sdf_data::TriangleMesh) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut s = String::new();
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {:.7} {:.7} {:.7}", v.x, v.y, v.z);
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s.into_bytes()
}
