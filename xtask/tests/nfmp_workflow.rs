//! The NFMP user-folder workflow (issues 20 and 15 item 7), run through the built binary on a
//! user-style demonstration folder written by `experiments::nfmp::user_folder` (its own
//! construction, not the benchmark generators): `train nfmp` reports the training-scene error,
//! `nfmp-infer` warns when the blend is nearly one-hot, `eval nfmp --train` scores retrieval,
//! and the reproduction keeps every NFMP model where `nfmp-infer --model` runs on it.

use std::path::Path;
use std::process::Command;

fn xtask(dir: &Path, args: &[&str]) -> (i32, String) {
    let bin = std::env::var("XTASK_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_xtask").into());
    let out = Command::new(bin)
        .args(args)
        .current_dir(dir)
        .env("RUST_LOG", "error")
        .output()
        .expect("the xtask binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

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

    // A start logit of 12 on the nearest code and a negligible learning rate keep the blend at
    // weight e¹²/(e¹² + 8) ≈ 0.99995 on one demonstration: the warning must name it.
    std::fs::write(
        d.join("one_hot.toml"),
        "[infer]\nstart_logit = 12.0\nlr = 1e-9\nsteps = 2\npixels_per_scene = 64\n",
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
    // The uniform start with the same learning rate stays at weights 1/9: no warning.
    std::fs::write(
        d.join("uniform.toml"),
        "[infer]\nstart_logit = 0.0\nlr = 1e-9\nsteps = 2\npixels_per_scene = 64\n",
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
