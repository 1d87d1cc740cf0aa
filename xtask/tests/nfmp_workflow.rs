//! The NFMP user-folder workflow (issues 20 and 15 item 7), run through the built binary on a
//! user-style demonstration folder written by `experiments::nfmp::user_folder` (its own
//! construction, not the benchmark generators): `train nfmp` reports the training-scene error,
//! `nfmp-infer` warns when the blend is nearly one-hot, `eval nfmp --train` scores retrieval,
//! and the reproduction keeps every NFMP model where `nfmp-infer --model` runs on it.

#[path = "support/xtask_bin.rs"]
mod support;

use std::path::Path;

use support::xtask;

/// A tiny training configuration (the test checks the workflow, not the accuracy).
const TINY_TRAIN: &str = "[train]\nhidden = 16\nlatent_dim = 16\nhyper_hidden = 16\npixels_per_scene = 64\nsteps_per_demo = 20\nvalidate_every = 0\nvalidate_after = 3\n\n[train.validation]\nsteps = 3\npixels_per_scene = 64\n";

#[test]
fn train_infer_and_eval_on_a_user_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    experiments::nfmp::user_folder::write(&d.join("data")).unwrap();
    std::fs::write(d.join("tiny.toml"), TINY_TRAIN).unwrap();
    let (code, err) = xtask(
        d,
        &[
            "train",
            "nfmp",
            "--data",
            "data/train_3x3",
            "--out",
            "model",
            "--quick",
            "--epochs",
            "3",
            "--config",
            "tiny.toml",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("training-scene error (scene-only inference on the 9 training scenes): mean"),
        "{err}"
    );
    let log = std::fs::read_to_string(d.join("model/train.json")).unwrap();
    assert!(log.contains("training_scene_error_deg"), "{log}");

    // With the photometric fit (the preset's cross-fade fit off), a start logit of 12 on the
    // nearest code and a negligible learning rate keep the blend at weight e¹²/(e¹² + 8) ≈
    // 0.99995 on one demonstration: the warning must name it.
    std::fs::write(
        d.join("one_hot.toml"),
        "[infer]\ncrossfade_blur = 0.0\nstart_logit = 12.0\nlr = 1e-9\nsteps = 2\npixels_per_scene = 64\n",
    )
    .unwrap();
    let scene = "data/test_4x4/demo_005/scene.png";
    let (code, err) = xtask(
        d,
        &[
            "nfmp-infer",
            "--model",
            "model",
            "--scene",
            scene,
            "--out",
            "a.csv",
            "--config",
            "one_hot.toml",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("warning: the blend is nearly one-hot (largest weight 1.000"),
        "{err}"
    );
    assert!(d.join("a.csv").is_file());
    // The photometric fit's uniform start with the same learning rate stays at weights 1/9: no
    // warning.
    std::fs::write(
        d.join("uniform.toml"),
        "[infer]\ncrossfade_blur = 0.0\nstart_logit = 0.0\nlr = 1e-9\nsteps = 2\npixels_per_scene = 64\n",
    )
    .unwrap();
    let (code, err) = xtask(
        d,
        &[
            "nfmp-infer",
            "--model",
            "model",
            "--scene",
            scene,
            "--out",
            "b.csv",
            "--config",
            "uniform.toml",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("demo 0: 0.111") || err.contains(": 0.111"),
        "{err}"
    );
    assert!(!err.contains("warning"), "{err}");

    let (code, err) = xtask(
        d,
        &[
            "eval",
            "nfmp",
            "--model",
            "model",
            "--data",
            "data/test_4x4",
            "--train",
            "data/train_3x3",
            "--out",
            "eval.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("retrieval (nearest training demonstration by scene loss): mean"),
        "{err}"
    );
    let eval = std::fs::read_to_string(d.join("eval.json")).unwrap();
    assert!(eval.contains("\"retrieval\""), "{eval}");

    // `eval nfmp --config`: the user's `[infer]` keys over the preset run, and the JSON records
    // them with the file and the preset it was read over.
    let few = "[infer]\nsteps = 3\npixels_per_scene = 64\n";
    std::fs::write(d.join("few.toml"), few).unwrap();
    let (code, err) = xtask(
        d,
        &[
            "eval",
            "nfmp",
            "--model",
            "model",
            "--data",
            "data/test_4x4",
            "--out",
            "few.json",
            "--config",
            "few.toml",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("few.json")).unwrap()).unwrap();
    assert_eq!(eval["infer"]["steps"], 3);
    assert_eq!(eval["infer"]["pixels_per_scene"], 64);
    let preset = experiments::nfmp::quick_infer_config();
    assert_ne!(preset.steps, 3, "the test must change a number");
    assert_eq!(eval["infer"]["lr"], preset.lr);
    assert_eq!(eval["preset_file"]["file"], "few.toml");
    assert_eq!(eval["preset_file"]["toml"], few);
    assert_eq!(
        eval["preset_file"]["over"]["file"],
        "crates/experiments/presets/nfmp-train-quick.toml"
    );

    inferred_trajectories_are_what_fk_reads(d, scene);
}

/// A serial robot of seven revolute joints named `q1`…`q7` (the user folder's joint names),
/// with alternating axes and 0.1 m links, limits wide enough for any trajectory.
fn seven_joint_urdf() -> String {
    let mut s =
        String::from("<?xml version=\"1.0\"?>\n<robot name=\"seven\">\n  <link name=\"l0\"/>\n");
    let axes = ["0 0 1", "0 1 0", "1 0 0"];
    for j in 1..=7 {
        s.push_str(&format!(
            "  <link name=\"l{j}\"/>\n  <joint name=\"q{j}\" type=\"revolute\">\n    <parent link=\"l{}\"/><child link=\"l{j}\"/>\n    <origin xyz=\"0.1 0.02 0.05\" rpy=\"0 0 0\"/>\n    <axis xyz=\"{}\"/>\n    <limit lower=\"-100\" upper=\"100\" effort=\"1\" velocity=\"1\"/>\n  </joint>\n",
            j - 1,
            axes[j % 3]
        ));
    }
    s.push_str("</robot>\n");
    s
}

/// One joint-trajectory format: the CSV `nfmp-infer` writes is what `fk` reads, and the fk of
/// each row equals robot-io's FK of the trajectory the library's `nfmp::infer` returns for the
/// same model, scene, settings and seed (< 1e-9 in every matrix entry).
fn inferred_trajectories_are_what_fk_reads(d: &Path, scene: &str) {
    std::fs::write(d.join("seven.urdf"), seven_joint_urdf()).unwrap();
    let (code, err) = xtask(
        d,
        &[
            "nfmp-infer",
            "--model",
            "model",
            "--scene",
            scene,
            "--out",
            "traj.csv",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(d.join("traj.csv")).unwrap();
    assert!(text.starts_with("time_s,q1,q2,q3,q4,q5,q6,q7\n"), "{text}");
    let (code, err) = xtask(
        d,
        &[
            "fk",
            "--urdf",
            "seven.urdf",
            "--joints",
            "traj.csv",
            "--out",
            "fk.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let fk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("fk.json")).unwrap()).unwrap();

    let dev = candle_core::Device::Cpu;
    let model = nfmp::NfmpModel::load(&d.join("model"), &dev).unwrap();
    let image = nfmp::SceneImage::read_png(&d.join(scene)).unwrap();
    let cfg = experiments::nfmp::quick_infer_config();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let traj = nfmp::infer(&model, &image, &cfg, &mut rng)
        .unwrap()
        .trajectory;
    let chain = robot_io::load_urdf(&d.join("seven.urdf"), None).unwrap();
    let rows = fk["rows"].as_array().unwrap();
    assert_eq!(rows.len(), traj.steps());
    let mut frames = vec![nalgebra::Isometry3::identity(); chain.num_links()];
    let mut worst = 0.0f64;
    for (i, row) in rows.iter().enumerate() {
        chain.forward_kinematics(traj.row(i), &mut frames).unwrap();
        let links = row["base_from_link"].as_array().unwrap();
        assert_eq!(links.len(), frames.len());
        for (m, f) in links.iter().zip(&frames) {
            let h = f.to_homogeneous();
            for r in 0..4 {
                for c in 0..4 {
                    let v = m[r][c].as_f64().unwrap();
                    worst = worst.max((v - h[(r, c)]).abs());
                }
            }
        }
    }
    assert!(worst < 1e-9, "largest fk difference {worst:e}");
}

#[test]
fn the_reproduction_keeps_every_nfmp_model_and_nfmp_infer_runs_on_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (code, err) = xtask(d, &["reproduce-paper", "nfmp", "--smoke", "--out", "r"]);
    assert_eq!(code, 0, "{err}");
    let models = d.join("r/nfmp/models");
    let mut names: Vec<String> = std::fs::read_dir(&models)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    // Smoke mode trains no corner subsets: one model per benchmark and the user folder.
    assert_eq!(
        names,
        [
            "around_obstacle_all",
            "between_walls_all",
            "reach_into_hole_all",
            "user_folder_all"
        ],
        "{err}"
    );
    let report = std::fs::read_to_string(d.join("r/nfmp/REPORT.md")).unwrap();
    assert!(report.contains("NFMP against nearest-demonstration retrieval"));
    // One unseen scene per model: the user folder's from disk, each benchmark's rendered by
    // its generator at the smoke size (16×16).
    let g = experiments::nfmp::generate::Generator::new().unwrap();
    let size = experiments::nfmp::mode_config(experiments::Size::Smoke).image_size;
    for name in &names {
        let scene = match experiments::nfmp::Task::ALL
            .iter()
            .find(|t| name == &format!("{}_all", t.name()))
        {
            None => "r/nfmp/user_folder/test_4x4/demo_003/scene.png".to_string(),
            Some(&t) => {
                let p = t.grid(4)[5].clone();
                let demo = g.demo(t, &p, size, "x".into()).unwrap();
                let path = format!("{name}.png");
                demo.scene.write_png(&d.join(&path)).unwrap();
                path
            }
        };
        let (code, err) = xtask(
            d,
            &[
                "nfmp-infer",
                "--model",
                &format!("r/nfmp/models/{name}"),
                "--scene",
                &scene,
                "--out",
                &format!("{name}.csv"),
            ],
        );
        assert_eq!(code, 0, "{name}: {err}");
        let csv = std::fs::read_to_string(d.join(format!("{name}.csv"))).unwrap();
        assert_eq!(csv.lines().filter(|l| !l.starts_with('t')).count(), 100);
    }
}

#[test]
fn the_ablation_reproduction_writes_its_report_figures_and_models_and_resumes_them() {
    // Issue 15 item 4 (thesis Fig. 4.2 and 4.3) at the smoke size.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (code, out, err) = support::xtask_out(
        d,
        &[
            "reproduce-paper",
            "nfmp-ablations",
            "--preset",
            "smoke",
            "--out",
            "r",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("nfmp-ablations   ran"), "{out}");
    let root = d.join("r/nfmp-ablations");
    let report = std::fs::read_to_string(root.join("REPORT.md")).unwrap();
    for needle in [
        "## Fig. 4.2: with and without the deformation field",
        "## Fig. 4.3: convex-hull codes against free codes at inference",
        "| no deformation, low frequency L=2 (b) |",
        "| no deformation, high frequency L=8 (c) |",
        "| free code, Adam lr 1e-3 |",
        "Codes on the line through the first two training codes",
    ] {
        assert!(report.contains(needle), "{needle}\n{report}");
    }
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("results.json")).unwrap()).unwrap();
    let tasks = results["tasks"].as_array().unwrap();
    let preset = experiments::nfmp::ablations::ablation_config(experiments::Size::Smoke);
    assert_eq!(tasks.len(), preset.tasks.len());
    for (t, choice) in tasks.iter().zip(&preset.tasks) {
        let name = t["task"].as_str().unwrap();
        assert_eq!(name, choice.name);
        // Three scene fields, each scored on the preset's unseen grids; convex and two free rates.
        assert_eq!(t["variants"].as_array().unwrap().len(), 3, "{name}");
        assert_eq!(t["codes"].as_array().unwrap().len(), 3, "{name}");
        for v in t["variants"].as_array().unwrap() {
            let scored = v["splits"].as_array().unwrap().len();
            assert_eq!(scored, choice.unseen_grids.len(), "{name}");
            assert!(v["splits"][0]["mean_deg"].as_f64().unwrap().is_finite());
        }
        // A free code leaves the hull, the convex one never does.
        let free = &t["codes"][2]["splits"][0]["hull_distance"];
        assert!(
            free.as_array()
                .unwrap()
                .iter()
                .any(|x| x.as_f64().unwrap() > 0.0)
        );
        for stem in [
            "fig4_2_scenes.png",
            "fig4_2_scenes.svg",
            "fig4_3_scenes.png",
            "fig4_3_trajectories.svg",
            "fig4_3_line.png",
            "fig4_3_line_motion.csv",
        ] {
            assert!(
                root.join(format!("{name}_{stem}")).is_file(),
                "{name}_{stem}"
            );
        }
        // Every model loads back with its scene field.
        for (field, tag) in [
            (
                nfmp::SceneField::TemplateDeformation,
                "template-deformation",
            ),
            (nfmp::SceneField::DirectLow, "direct-low"),
            (nfmp::SceneField::DirectHigh, "direct-high"),
        ] {
            let model = nfmp::NfmpModel::load(
                &root.join(format!("models/{name}_{tag}")),
                &candle_core::Device::Cpu,
            )
            .unwrap();
            assert_eq!(model.config().scene_field, field, "{name} {tag}");
        }
    }
    for f in [
        "fig4_2_errors.svg",
        "fig4_2_errors.csv",
        "fig4_2_psnr.svg",
        "fig4_3_errors.svg",
    ] {
        assert!(root.join(f).is_file(), "{f}");
    }
    // A rerun keeps the six trained models and prints the same errors.
    let (code, _, err2) = support::xtask_out(
        d,
        &[
            "reproduce-paper",
            "nfmp-ablations",
            "--preset",
            "smoke",
            "--out",
            "r",
        ],
    );
    assert_eq!(code, 0, "{err2}");
    assert_eq!(
        err2.matches("kept the model trained earlier").count(),
        6,
        "{err2}"
    );
    let again: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("results.json")).unwrap()).unwrap();
    let per_scene = |t: &serde_json::Value| -> Vec<serde_json::Value> {
        let mut v = Vec::new();
        for group in ["variants", "codes"] {
            for m in t[group].as_array().unwrap() {
                for s in m["splits"].as_array().unwrap() {
                    v.push(s["per_scene_deg"].clone());
                }
            }
        }
        v
    };
    for (a, b) in tasks.iter().zip(again["tasks"].as_array().unwrap()) {
        assert_eq!(per_scene(a), per_scene(b));
    }
}

#[test]
fn the_sdf_scene_reproduction_writes_its_report_and_scores_every_unseen_scene() {
    // Issue 15 item 2 at the smoke size: the pipeline, not its accuracy.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (code, out, err) = support::xtask_out(
        d,
        &[
            "reproduce-paper",
            "nfmp-sdf",
            "--preset",
            "smoke",
            "--out",
            "r",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("nfmp-sdf") && out.contains(" ran "), "{out}");
    let root = d.join("r/nfmp-sdf");
    let report = std::fs::read_to_string(root.join("REPORT.md")).unwrap();
    for needle in [
        "## SDF scenes with joint-space motions (issue 15 item 2)",
        "| NFMP (SDF scene fit) |",
        "| CNMP (task parameters) |",
        "| TP-ProMP (task parameters) |",
        "Marching-cubes reconstructions",
    ] {
        assert!(report.contains(needle), "{needle}\n{report}");
    }
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("results.json")).unwrap()).unwrap();
    let scores = results["result"]["test_scores"].as_array().unwrap();
    assert_eq!(scores.len(), 4);
    for s in scores {
        assert_eq!(s["errors_deg"].as_array().unwrap().len(), 16, "{s}");
    }
    for m in results["result"]["meshes"].as_array().unwrap() {
        assert!(root.join(m["file"].as_str().unwrap()).is_file(), "{m}");
    }
    // Its sizes are fixed in code: a --config file is refused by name.
    std::fs::write(d.join("mine.toml"), "seed = 1\n").unwrap();
    let (code, _, err) = support::xtask_out(
        d,
        &[
            "reproduce-paper",
            "nfmp-sdf",
            "--preset",
            "smoke",
            "--config",
            "mine.toml",
            "--out",
            "r2",
        ],
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("`nfmp-sdf` has no preset file"), "{err}");
}
