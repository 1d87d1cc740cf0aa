//! Process-level tests of `cargo xtask`: the output guard refuses before any work (issue 18's
//! reproductions), out-of-range or ignored command-line numbers are errors, every "no result"
//! (no grasp, an unreachable IK target) exits non-zero with a message, and `--config` is read
//! over the preset and embedded in the report.
//!
//! Each test runs the built binary in a fresh temporary folder; the refusals happen before the
//! command reads or computes anything (milliseconds each), the "no result" runs and the smoke
//! thesis reproduction take seconds.

#[path = "support/xtask_bin.rs"]
mod support;

use std::path::Path;

use support::{xtask, xtask_out};

/// Asserts that the guard refused: exit 1, a message naming the output and the input.
fn assert_refused(dir: &Path, args: &[&str], output: &str, input: &str) {
    let (code, err) = xtask(dir, args);
    assert_eq!(code, 1, "{args:?}: {err}");
    assert!(err.contains("refusing to write"), "{args:?}: {err}");
    assert!(
        err.contains(output) && err.contains(input),
        "{args:?}: {err}"
    );
}

/// A closed unit cube (OBJ, outward faces).
const CUBE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\n\
f 4 1 5\nf 4 5 8\n";

const POINTS: &str = "x,y,z\n0.5,0.5,0.5\n2,0,0\n";

/// A one-joint robot without meshes.
const URDF: &str = r#"<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <link name="arm"/>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>
"#;

fn folder_with(files: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in files {
        let p = dir.path().join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    dir
}

#[test]
fn sdf_output_through_a_missing_folder_keeps_the_points() {
    // Issue 18: `--out ./missing/../points.csv` overwrote the input points.
    let dir = folder_with(&[("cube.obj", CUBE_OBJ), ("points.csv", POINTS)]);
    let args = [
        "sdf",
        "--mesh",
        "cube.obj",
        "--points",
        "points.csv",
        "--out",
        "./missing/../points.csv",
    ];
    assert_refused(dir.path(), &args, "./missing/../points.csv", "points.csv");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("points.csv")).unwrap(),
        POINTS
    );
    assert!(!dir.path().join("missing").exists());
    // The same command with a separate output runs (the guard lets it through).
    let args = [
        "sdf",
        "--mesh",
        "cube.obj",
        "--points",
        "points.csv",
        "--out",
        "new/d.csv",
    ];
    let (code, err) = xtask(dir.path(), &args);
    assert_eq!(code, 0, "{err}");
    assert!(dir.path().join("new/d.csv").exists());
}

#[test]
fn sdf_output_extension_is_checked_before_the_work() {
    let dir = folder_with(&[("cube.obj", CUBE_OBJ), ("points.csv", POINTS)]);
    let args = [
        "sdf",
        "--mesh",
        "cube.obj",
        "--points",
        "points.csv",
        "--out",
        "d.pcd",
    ];
    let (code, out, err) = xtask_out(dir.path(), &args);
    assert_eq!(code, 1);
    assert!(err.contains("unknown extension"), "{err}");
    // Refused before reading the mesh and computing the distances.
    assert!(!out.contains("read mesh"), "{out}");
}

#[test]
fn fk_output_through_a_missing_folder_keeps_the_joints() {
    let dir = folder_with(&[("one.urdf", URDF), ("q.csv", "j\n0.5\n")]);
    let args = [
        "fk",
        "--urdf",
        "one.urdf",
        "--joints",
        "q.csv",
        "--out",
        "missing/../q.csv",
    ];
    assert_refused(dir.path(), &args, "missing/../q.csv", "q.csv");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("q.csv")).unwrap(),
        "j\n0.5\n"
    );
    let args = [
        "fk",
        "--urdf",
        "one.urdf",
        "--joints",
        "q.csv",
        "--out",
        "m/../one.urdf",
    ];
    assert_refused(dir.path(), &args, "m/../one.urdf", "one.urdf");
    // `--list-joints` with an output is a contradiction, not a silently ignored flag.
    let (code, _) = xtask(
        dir.path(),
        &[
            "fk",
            "--urdf",
            "one.urdf",
            "--list-joints",
            "--out",
            "x.json",
        ],
    );
    assert_eq!(code, 2);
}

#[test]
fn transfer_outputs_inside_the_model_or_over_the_cloud_are_refused() {
    let dir = folder_with(&[
        ("m/model.json", "{}"),
        ("m/model.safetensors", "x"),
        ("cloud.xyz", "0 0 0\n"),
    ]);
    // Issue 18: `transfer --out M/model.json` destroyed the model.
    let args = [
        "transfer",
        "--model",
        "m",
        "--cloud",
        "cloud.xyz",
        "--out",
        "m/model.json",
    ];
    assert_refused(dir.path(), &args, "m/model.json", "`m`");
    // `--png` through a missing folder onto the cloud.
    let args = [
        "transfer",
        "--model",
        "m",
        "--cloud",
        "cloud.xyz",
        "--out",
        "g.json",
        "--png",
        "missing/../cloud.xyz",
    ];
    assert_refused(dir.path(), &args, "missing/../cloud.xyz", "cloud.xyz");
    // The same file for both outputs.
    let args = [
        "transfer",
        "--model",
        "m",
        "--cloud",
        "cloud.xyz",
        "--out",
        "g.json",
        "--png",
        "x/../g.json",
    ];
    let (code, err) = xtask(dir.path(), &args);
    assert_eq!(code, 1);
    assert!(err.contains("one file"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("m/model.json")).unwrap(),
        "{}"
    );
}

#[test]
fn nfmp_outputs_over_the_model_or_the_data_are_refused() {
    let dir = folder_with(&[
        ("model.safetensors", "x"),
        ("model.json", "{}"),
        ("scene.png", "p"),
        ("d/demo_000/trajectory.csv", "t,q1\n0,0\n"),
        ("d/demo_000/scene.png", "p"),
    ]);
    // Issue 18: `nfmp-infer --out model.json` destroyed the model's config.
    let args = [
        "nfmp-infer",
        "--model",
        "model.safetensors",
        "--scene",
        "scene.png",
        "--out",
        "model.json",
    ];
    assert_refused(dir.path(), &args, "model.json", "model.json");
    let args = [
        "nfmp-infer",
        "--model",
        "model.safetensors",
        "--scene",
        "scene.png",
        "--out",
        "t.csv",
        "--reconstruction",
        "missing/../scene.png",
    ];
    assert_refused(dir.path(), &args, "missing/../scene.png", "scene.png");
    // Issue 18: `train nfmp --out D/demo_000/trajectory.csv` destroyed the data set.
    // A model is a folder now: the trajectory file is refused as an output folder, and a
    // folder inside the data set as lying inside an input.
    let args = [
        "train",
        "nfmp",
        "--data",
        "d",
        "--out",
        "d/demo_000/trajectory.csv",
    ];
    let (code, err) = xtask(dir.path(), &args);
    assert_eq!(code, 1, "{args:?}: {err}");
    assert!(err.contains("d/demo_000/trajectory.csv"), "{err}");
    let args = ["train", "nfmp", "--data", "d", "--out", "d/model"];
    assert_refused(dir.path(), &args, "d/model", "`d`");
    // `eval nfmp --out` inside the data folder.
    let args = [
        "eval",
        "nfmp",
        "--model",
        "model.safetensors",
        "--data",
        "d",
        "--out",
        "d/errors.json",
    ];
    assert_refused(dir.path(), &args, "d/errors.json", "`d`");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("d/demo_000/trajectory.csv")).unwrap(),
        "t,q1\n0,0\n"
    );
}

#[test]
fn train_nfmp_refuses_a_json_output_before_training() {
    // Issue 18: `train nfmp --out x.json` refused only after training. NFMP models are folders
    // now (issue 17), so an `--out` that is an existing file (the user's `x.json`) is refused,
    // and before any work: the data folder holds no demonstrations, and reading it would fail
    // with another message, so this one comes first.
    let dir = folder_with(&[("d/readme.txt", "empty"), ("x.json", "{\"mine\": 1}")]);
    let (code, err) = xtask(
        dir.path(),
        &["train", "nfmp", "--data", "d", "--out", "x.json"],
    );
    assert_eq!(code, 1);
    assert!(err.contains("must be a folder"), "{err}");
    assert!(!err.contains("holds no demonstrations"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("x.json")).unwrap(),
        "{\"mine\": 1}"
    );
}

#[test]
fn numbers_that_size_work_are_bounded_at_parse_time() {
    let dir = tempfile::tempdir().unwrap();
    // Issue 18: `--steps 100000000` aborted allocating the trajectory.
    for args in [
        &[
            "nfmp-infer",
            "--model",
            "m",
            "--scene",
            "s",
            "--out",
            "o",
            "--steps",
            "100000000",
        ][..],
        &[
            "train", "nfmp", "--data", "d", "--out", "o", "--epochs", "0",
        ],
        &[
            "train",
            "nfmp",
            "--data",
            "d",
            "--out",
            "o",
            "--epochs",
            "100000001",
        ],
        &["train", "grasp-transfer", "--epochs", "0"],
        &["eval", "grasp-alignment", "--epochs", "1000000"],
        &["bench", "steps", "--steps", "3"],
        &["bench", "tasks", "--runs", "0"],
        &["bench", "steps", "--series", "0"],
    ] {
        let (code, err) = xtask(dir.path(), args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("is not in"), "{args:?}: {err}");
    }
}

#[test]
fn benchmark_flags_that_would_be_ignored_are_errors() {
    // Issue 17: `bench fk --steps 3` was accepted and ignored; each benchmark is now a
    // subcommand with its own flags, so another's flag is a usage error.
    let dir = tempfile::tempdir().unwrap();
    for (args, flag) in [
        (&["bench", "fk", "--steps", "20"][..], "--steps"),
        (&["bench", "sdf", "--runs", "2"], "--runs"),
        (&["bench", "steps", "--tasks", "nfmp-query"], "--tasks"),
        (&["bench", "tasks", "--path", "fused"], "--path"),
        (&["bench", "tasks", "--series", "3"], "--series"),
        (&["bench", "all", "--steps", "20"], "--steps"),
    ] {
        let (code, err) = xtask(dir.path(), args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(
            err.contains("unexpected argument") && err.contains(flag),
            "{args:?}: {err}"
        );
    }
}

/// One spelling of a size (issue 17): `--preset`; the old flags are hidden aliases with a
/// deprecation note; `reproduce-paper` without a size runs quick and says so, and `--preset full`
/// prints its time estimate before any work. Each run stops at the output guard (an existing
/// file as `--out`), so nothing is computed.
#[test]
fn sizes_are_spelled_preset_and_the_old_flags_are_deprecated_aliases() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("taken"), "x").unwrap();
    let run = |args: &[&str]| xtask(dir.path(), args);

    let (code, err) = run(&["reproduce-paper", "thesis", "--out", "taken"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("no size given; running `--preset quick`"),
        "{err}"
    );

    let (code, err) = run(&["reproduce-paper", "thesis", "--smoke", "--out", "taken"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("`--smoke` is deprecated; spell it `--preset smoke`"),
        "{err}"
    );
    let (_, err) = run(&[
        "reproduce-paper",
        "thesis",
        "--preset",
        "smoke",
        "--out",
        "taken",
    ]);
    assert!(
        !err.contains("deprecated") && !err.contains("no size given"),
        "{err}"
    );

    let (code, err) = run(&[
        "reproduce-paper",
        "all",
        "--preset",
        "full",
        "--out",
        "taken",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("estimate for the full configuration"), "{err}");
    assert!(err.contains("62 h") && err.contains("26 h"), "{err}");

    // Two sizes at once are a command-line error (clap exits 2).
    let (code, err) = run(&["reproduce-paper", "thesis", "--quick", "--preset", "full"]);
    assert_eq!(code, 2, "{err}");
    let (code, err) = run(&["gen-data", "nfmp", "--quick", "--smoke", "--out", "x"]);
    assert_eq!(code, 2, "{err}");
}

/// Asserts a run that found no result: exit 1 (an error, not a usage error) and a message
/// containing each of `needles`.
fn assert_no_result(dir: &Path, args: &[&str], needles: &[&str]) {
    let (code, out, err) = xtask_out(dir, args);
    assert_eq!(code, 1, "{args:?}\nstdout: {out}\nstderr: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in\n{err}");
    }
}

#[test]
fn an_unreachable_ik_target_exits_non_zero_naming_it() {
    // The one-joint robot's `arm` link sits at the base origin: a target 5 m away is out of
    // reach of every joint value.
    let target = r#"{"frame": "base", "base_from_target": [[[1,0,0,5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]],
        "config": {"position_only": true, "restarts": 2}}"#;
    let dir = folder_with(&[("one.urdf", URDF), ("target.json", target)]);
    let args = [
        "ik",
        "--urdf",
        "one.urdf",
        "--link",
        "arm",
        "--target",
        "target.json",
        "--out",
        "ik.json",
    ];
    assert_no_result(
        dir.path(),
        &args,
        &["1 of 1 targets not reached", "target 0"],
    );
    // A reachable target (the link's own pose at j = 0) exits 0 through the same path.
    let reachable = r#"{"frame": "base", "base_from_target": [[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]],
        "config": {"position_only": true, "restarts": 2}}"#;
    std::fs::write(dir.path().join("target.json"), reachable).unwrap();
    let (code, err) = xtask(dir.path(), &args);
    assert_eq!(code, 0, "{err}");
}

/// A part model folder with fresh (untrained) weights at the smoke size.
fn untrained_part_model(dir: &Path) {
    let cfg = grasp_transfer::presets::PresetName::Smoke.preset().train;
    let model = grasp_transfer::PartModel::new("handle", &cfg, &candle_core::Device::Cpu).unwrap();
    grasp_transfer::save_model(&model, dir).unwrap();
}

#[test]
fn transfer_with_no_grasp_exits_non_zero_with_a_message() {
    let dir = folder_with(&[("cloud.xyz", "0 0 0\n0.01 0 0\n0 0.01 0\n0 0 0.01\n")]);
    untrained_part_model(&dir.path().join("m"));
    // A crop box that keeps none of the cloud's points: nothing to fit, no grasp.
    let args = [
        "transfer",
        "--model",
        "m",
        "--cloud",
        "cloud.xyz",
        "--crop",
        "5,5,5,6,6,6",
        "--out",
        "g.json",
    ];
    assert_no_result(dir.path(), &args, &["cloud.xyz", "0 points"]);
    assert!(!dir.path().join("g.json").exists());

    // A solid block of points 30 cm wide, the candidate at its centre: every hypothesis puts
    // the open hand inside the cloud, the collision filter removes them all, and the command
    // says so (the empty grasp file is written for inspection).
    let mut block = String::new();
    for i in 0..21 {
        for j in 0..21 {
            for k in 0..21 {
                let c = |n: i32| -0.15 + 0.015 * n as f64;
                block.push_str(&format!("{} {} {}\n", c(i), c(j), c(k)));
            }
        }
    }
    std::fs::write(dir.path().join("block.xyz"), block).unwrap();
    let centre = r#"{"frame": "world", "grasps": [{"position": [0, 0, 0], "orientation_xyzw": [0, 0, 0, 1], "width": 0.08}]}"#;
    std::fs::write(dir.path().join("centre.json"), centre).unwrap();
    let args = [
        "transfer",
        "--model",
        "m",
        "--cloud",
        "block.xyz",
        "--candidates",
        "centre.json",
        "--preset",
        "smoke",
        "--out",
        "g.json",
    ];
    assert_no_result(
        dir.path(),
        &args,
        &["no collision-free grasp found", "removed for collision"],
    );
    let written = std::fs::read_to_string(dir.path().join("g.json")).unwrap();
    assert!(written.contains("\"grasps\": []"), "{written}");
}

#[test]
fn reproduce_paper_config_is_read_over_the_preset_and_embedded_in_the_report() {
    // Fewer optimisation steps than the smoke preset's 300 and 400: the run must use them
    // and the record must carry the user's file and the preset it was read over.
    let mine = "# mine\n[spectral]\nsteps = 37\n\n[align]\nsteps = 23\n";
    let dir = folder_with(&[("mine.toml", mine)]);
    let args = [
        "reproduce-paper",
        "thesis",
        "--preset",
        "smoke",
        "--config",
        "mine.toml",
        "--out",
        "r",
    ];
    let (code, err) = xtask(dir.path(), &args);
    assert_eq!(code, 0, "{err}");
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("r/thesis/thesis.json")).unwrap())
            .unwrap();
    assert_eq!(record["config"]["spectral"]["steps"], 37);
    assert_eq!(record["config"]["align"]["steps"], 23);
    // Untouched keys keep the preset's values.
    assert_eq!(record["config"]["spectral"]["size"], 24);
    assert_eq!(record["preset_file"]["file"], "mine.toml");
    assert_eq!(record["preset_file"]["toml"], mine);
    assert_eq!(
        record["preset_file"]["over"]["file"],
        "crates/experiments/presets/thesis-smoke.toml"
    );
    let report = std::fs::read_to_string(dir.path().join("r/thesis/REPORT.md")).unwrap();
    assert!(
        report.contains("`mine.toml`") && report.contains("thesis-smoke.toml"),
        "{report}"
    );

    // A key the preset does not have is refused naming the file, the line and the key.
    std::fs::write(dir.path().join("bad.toml"), "[spectral]\nstepz = 3\n").unwrap();
    let args = [
        "reproduce-paper",
        "thesis",
        "--preset",
        "smoke",
        "--config",
        "bad.toml",
        "--out",
        "r2",
    ];
    let (code, out, err) = xtask_out(dir.path(), &args);
    assert_eq!(code, 1, "{err}");
    // The summary row on stdout carries the reproduction's error.
    assert!(
        out.contains("FAILED")
            && out.contains("bad.toml")
            && out.contains("line 2")
            && out.contains("stepz"),
        "{out}\n{err}"
    );
    // One file cannot hold every reproduction's preset.
    let (code, err) = xtask(
        dir.path(),
        &[
            "reproduce-paper",
            "all",
            "--preset",
            "smoke",
            "--config",
            "mine.toml",
            "--out",
            "r3",
        ],
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("needs one reproduction"), "{err}");
}

/// The built-in Panda's 7 arm joints in the URDF's order (the finger joint is the 8th).
const PANDA_ARM: [&str; 7] = [
    "panda_joint1",
    "panda_joint2",
    "panda_joint3",
    "panda_joint4",
    "panda_joint5",
    "panda_joint6",
    "panda_joint7",
];

#[test]
fn fk_hold_fills_the_held_joint_as_a_full_csv_would() {
    // Two arm configurations; the second algorithm is the same FK on the full 8-joint CSV with
    // the finger value written out.
    let rows = [
        [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
        [0.3, -0.5, 0.2, -2.0, 0.1, 1.8, 0.4],
    ];
    let arm_csv = format!(
        "{}\n{}\n",
        PANDA_ARM.join(","),
        rows.iter()
            .map(|r| r.map(|v| v.to_string()).join(","))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let full_csv = format!(
        "{},panda_finger_joint1\n{}\n",
        PANDA_ARM.join(","),
        rows.iter()
            .map(|r| format!("{},0.03", r.map(|v| v.to_string()).join(",")))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let dir = folder_with(&[("arm.csv", &arm_csv), ("full.csv", &full_csv)]);
    // Without --hold the 7-joint file is refused, naming the file.
    let (code, err) = xtask(
        dir.path(),
        &["fk", "--joints", "arm.csv", "--out", "a.json"],
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("arm.csv"), "{err}");
    let (code, err) = xtask(
        dir.path(),
        &[
            "fk",
            "--joints",
            "arm.csv",
            "--hold",
            "panda_finger_joint1=0.03",
            "--out",
            "held.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let (code, err) = xtask(
        dir.path(),
        &["fk", "--joints", "full.csv", "--out", "full.json"],
    );
    assert_eq!(code, 0, "{err}");
    let held: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("held.json")).unwrap())
            .unwrap();
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("full.json")).unwrap())
            .unwrap();
    assert_eq!(held, full);
    // A joint the URDF does not have, and a value that is not a number, are refused by name.
    for (hold, what) in [
        ("gripper=0.03", "gripper"),
        ("panda_finger_joint1=wide", "wide"),
        ("panda_finger_joint1", "NAME=VALUE"),
    ] {
        let (code, err) = xtask(
            dir.path(),
            &[
                "fk", "--joints", "arm.csv", "--hold", hold, "--out", "x.json",
            ],
        );
        assert_eq!(code, 1, "{hold}: {err}");
        assert!(err.contains(what), "{hold}: {err}");
    }
}

#[test]
fn eval_grasp_alignment_reads_config_over_the_preset_and_embeds_it() {
    let toml = "[alignment]\nmax_angle_deg = 12.5\n\n[alignment.train]\nbatch_size = 2\n";
    let dir = folder_with(&[("align.toml", toml)]);
    let (code, err) = xtask(
        dir.path(),
        &[
            "eval",
            "grasp-alignment",
            "--preset",
            "smoke",
            "--config",
            "align.toml",
            "--epochs",
            "2",
            "--out",
            "align.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("align.json")).unwrap())
            .unwrap();
    assert_eq!(record["config"]["max_angle_deg"], 12.5);
    assert_eq!(record["config"]["train"]["batch_size"], 2);
    assert_eq!(record["config"]["train"]["epochs"], 2);
    assert_eq!(record["config_file"]["text"], toml);
    // A key the layout does not have is an error naming the file and the key.
    std::fs::write(
        dir.path().join("bad.toml"),
        "[alignment]\nmax_angel_deg = 1.0\n",
    )
    .unwrap();
    let (code, err) = xtask(
        dir.path(),
        &[
            "eval",
            "grasp-alignment",
            "--preset",
            "smoke",
            "--config",
            "bad.toml",
        ],
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("max_angel_deg"),
        "{err}"
    );
}
