//! Integration tests of the nfmp crate: demonstration files (round trips, bad inputs) and the model (training, inference, baselines).

use std::path::Path;

use nfmp::{Demonstration, Error, SceneImage, Trajectory, read_demos, write_demos};

fn image(w: usize, h: usize, seed: u8) -> SceneImage {
    let rgb = (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect();
    SceneImage::new(w, h, rgb).unwrap()
}

fn trajectory(steps: usize, dof: usize) -> Trajectory {
    let t = (0..steps).map(|i| i as f64 / (steps - 1) as f64).collect();
    let q = (0..steps * dof)
        .map(|i| (i as f64 * 0.37).sin() * 1.3 + 1e-17 * i as f64)
        .collect();
    Trajectory::new(t, q, dof).unwrap()
}

#[test]
fn png_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let img = image(7, 5, 3);
    let p = dir.path().join("x.png");
    img.write_png(&p).unwrap();
    let back = SceneImage::read_png(&p).unwrap();
    assert_eq!(back, img);
    assert_eq!(back.pixel(4, 6), {
        let i = (4 * 7 + 6) * 3;
        let f = |k: usize| (k as u8).wrapping_mul(31).wrapping_add(3);
        [f(i), f(i + 1), f(i + 2)]
    });
}

/// CRC-32 (ISO-HDLC, the PNG chunk checksum), bit by bit: an independent implementation.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}

#[test]
fn png_claiming_100000_by_100000_pixels_is_refused_before_decoding() {
    // Issue 18: a 69-byte PNG claiming 100000 × 100000 aborted `nfmp-infer` allocating 30 GB.
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&100_000u32.to_be_bytes());
    ihdr.extend_from_slice(&100_000u32.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8-bit RGB, deflate, no filter, no interlace
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x63, 0, 0, 0, 0, 1, 0, 1, 0, 0],
    ));
    png.extend(chunk(b"IEND", &[]));
    assert_eq!(png.len(), 69);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.png");
    std::fs::write(&p, &png).unwrap();
    let msg = SceneImage::read_png(&p).unwrap_err().to_string();
    assert!(
        msg.contains("huge.png") && msg.contains("100000x100000"),
        "{msg}"
    );
    // The same header with a small size passes the check (and then fails on its data, or not).
    let mut small = png.clone();
    small[16..24].copy_from_slice(&[0, 0, 0, 1, 0, 0, 0, 1]);
    let crc = crc32(&small[12..29]);
    small[29..33].copy_from_slice(&crc.to_be_bytes());
    let r = SceneImage::from_png_bytes(&small, &p);
    assert!(!matches!(r, Err(Error::ImageTooLarge { .. })), "{r:?}");
}

#[test]
fn csv_round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let tr = trajectory(13, 7);
    let p = dir.path().join("t.csv");
    tr.write_csv(&p).unwrap();
    let back = Trajectory::read_csv(&p).unwrap();
    assert_eq!(back, tr);
    assert_eq!(back.dof(), 7);
    assert!(
        std::fs::read_to_string(&p)
            .unwrap()
            .starts_with("time_s,q1,q2,")
    );
}

#[test]
fn demo_folder_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let demos: Vec<Demonstration> = (0..3)
        .map(|i| Demonstration {
            name: format!("demo_{i:03}"),
            scene: image(8, 6, i as u8),
            trajectory: trajectory(10, 3),
            task_params: Some(vec![i as f64 * 0.1, -0.5]),
        })
        .collect();
    write_demos(dir.path(), &demos).unwrap();
    let back = read_demos(dir.path()).unwrap();
    assert_eq!(back, demos);
}

fn err_text(e: Error) -> String {
    e.to_string()
}

/// The CSV error of parsing `text` as the trajectory `f.csv`: (line, message).
fn csv_err(text: &str) -> (usize, String) {
    match Trajectory::parse_csv(text, Path::new("f.csv")).unwrap_err() {
        Error::File(e @ nf_io::Error::Csv { line, .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("f.csv"), "{msg}");
            (line, msg)
        }
        other => panic!("{text:?}: expected a csv error, got {other}"),
    }
}

#[test]
fn ragged_rows_are_rejected_with_line() {
    let (line, msg) = csv_err("t,q1,q2\n0,1,2\n1,2\n");
    assert_eq!(line, 3, "{msg}");
    assert!(msg.contains("2 fields, expected 3"), "{msg}");
}

#[test]
fn nan_and_garbage_are_rejected() {
    let (line, msg) = csv_err("t,q1\n0,1\n1,NaN\n");
    assert_eq!(line, 3, "{msg}");
    assert!(
        msg.contains("field 2 `NaN` is not a finite number"),
        "{msg}"
    );
    let (_, msg) = csv_err("t,q1\n0,1\n1,inf\n");
    assert!(msg.contains("`inf`"), "{msg}");
    let (line, msg) = csv_err("t,q1\n0,1\n1,x2\n");
    assert_eq!(line, 3, "{msg}");
    assert!(msg.contains("`x2`"), "{msg}");
}

#[test]
fn degenerate_trajectories_are_rejected() {
    for text in [
        "t\n0\n1\n",
        "t,q1\n0,1\n",
        "q1,q2\n1,1\n0,2\n",
        "0,1\n1,2\n",
        "",
    ] {
        let e = Trajectory::parse_csv(text, Path::new("d.csv")).unwrap_err();
        assert!(matches!(e, Error::Trajectory { .. }), "{text:?}: {e}");
    }
    // Time that does not increase is the CSV reader's error, on its line.
    let (line, msg) = csv_err("t,q1\n1,1\n0,2\n");
    assert_eq!(line, 3, "{msg}");
}

/// A trajectory file as earlier versions of this crate wrote it (`Trajectory::to_csv` before
/// the one joint-trajectory format): header `t,q1,...,qn`, values in Rust's `{:?}` form.
const OLD_NFMP_CSV: &str = "t,q1,q2\n0.0,0.1,-0.2\n0.5,0.30000000000000004,1e-7\n1.0,-3.0,2.5\n";

#[test]
fn old_nfmp_trajectory_files_still_read() {
    let tr = Trajectory::parse_csv(OLD_NFMP_CSV, Path::new("old.csv")).unwrap();
    assert_eq!(tr.t(), &[0.0, 0.5, 1.0]);
    assert_eq!(tr.q(), &[0.1, -0.2, 0.1 + 0.2, 1e-7, -3.0, 2.5]);
    assert_eq!(tr.joint_names(), &["q1".to_string(), "q2".to_string()]);
    // Written back in the one format: `time_s` and the same names.
    assert!(tr.to_csv().unwrap().starts_with("time_s,q1,q2\n"));
    // A header-less file (which the old reader took as `t,q1,...`) is refused, saying which
    // header line to add.
    let e = Trajectory::parse_csv("0,1,2\n1,3,4\n", Path::new("bare.csv")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("bare.csv") && msg.contains("no header") && msg.contains("`t,q1,q2`"),
        "{msg}"
    );
    // And a header without a time column names the fix too.
    let e = Trajectory::parse_csv("a,b\n1,3\n2,4\n", Path::new("nt.csv")).unwrap_err();
    assert!(e.to_string().contains("must start with `time_s`"), "{e}");
}

#[test]
fn joint_names_are_kept_and_checked() {
    let tr = trajectory(4, 2)
        .with_joint_names(vec!["shoulder".into(), "elbow".into()])
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    tr.write_csv(&p).unwrap();
    assert!(
        std::fs::read_to_string(&p)
            .unwrap()
            .starts_with("time_s,shoulder,elbow\n")
    );
    assert_eq!(Trajectory::read_csv(&p).unwrap(), tr);
    let e = trajectory(4, 2)
        .with_joint_names(vec!["a".into(), "a".into()])
        .unwrap_err();
    assert!(e.to_string().contains("repeated"), "{e}");
    let e = trajectory(4, 2)
        .with_joint_names(vec!["a".into()])
        .unwrap_err();
    assert!(e.to_string().contains("1 joint names for 2 joints"), "{e}");
}

#[test]
fn non_rgb_png_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgba.png");
    {
        let f = std::fs::File::create(&p).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), 2, 2);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()
            .unwrap()
            .write_image_data(&[0u8; 16])
            .unwrap();
    }
    let e = SceneImage::read_png(&p).unwrap_err();
    assert!(matches!(e, Error::ImageFormat { .. }), "{e}");
    assert!(err_text(e).contains("rgba.png"));
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    assert!(matches!(
        SceneImage::read_png(&junk).unwrap_err(),
        Error::PngDecode { .. }
    ));
}

#[test]
fn inconsistent_demos_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mk = |name: &str, w: usize| Demonstration {
        name: name.into(),
        scene: image(w, 4, 0),
        trajectory: trajectory(5, 2),
        task_params: None,
    };
    write_demos(dir.path(), &[mk("a", 4), mk("b", 5)]).unwrap();
    let e = read_demos(dir.path()).unwrap_err();
    assert!(
        matches!(
            e,
            Error::ImageSize {
                width: 5,
                expected_width: 4,
                ..
            }
        ),
        "{e}"
    );
    assert!(err_text(e).contains("scene.png"));

    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        read_demos(empty.path()).unwrap_err(),
        Error::NoDemos { .. }
    ));
    std::fs::create_dir(empty.path().join("x")).unwrap();
    let e = read_demos(empty.path()).unwrap_err();
    assert!(matches!(e, Error::Demo { .. }) && err_text(e).contains("scene.png"));
}

#[test]
fn bad_pixel_buffer_is_rejected() {
    assert!(matches!(
        SceneImage::new(2, 2, vec![0; 11]).unwrap_err(),
        Error::PixelBuffer { expected: 12, .. }
    ));
}

// ---------------------------------------------------------------------------------------------
// Model tests on a tiny synthetic task whose truth is known in closed form.

use nfmp::{InferConfig, TrainConfig, infer_many, mean_joint_error_deg, train};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A 16×16 scene: a red left part and a grey right part split at column 3 + 10p (anti-aliased),
/// with a fixed blue band at the bottom.
fn toy_scene(p: f64) -> SceneImage {
    let (w, h) = (16, 16);
    let edge = 3.0 + 10.0 * p;
    let mut rgb = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        for c in 0..w {
            let a = (edge - c as f64).clamp(0.0, 1.0);
            let mix = |fg: f64, bg: f64| ((a * fg + (1.0 - a) * bg) * 255.0).round() as u8;
            if r >= 12 {
                rgb.extend([60, 80, 170]);
            } else {
                rgb.extend([mix(0.8, 0.45), mix(0.2, 0.45), mix(0.2, 0.5)]);
            }
        }
    }
    SceneImage::new(w, h, rgb).unwrap()
}

/// 2 joints, 20 steps: q1 = 0.5 + 0.8p·sin(πt), q2 = −0.3 + (p − 0.5)·t.
fn toy_trajectory(p: f64) -> Trajectory {
    let n = 20;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
    let q = t
        .iter()
        .flat_map(|&t| {
            [
                0.5 + 0.8 * p * (std::f64::consts::PI * t).sin(),
                -0.3 + (p - 0.5) * t,
            ]
        })
        .collect();
    Trajectory::new(t, q, 2).unwrap()
}

fn toy_demos(ps: &[f64]) -> Vec<Demonstration> {
    ps.iter()
        .enumerate()
        .map(|(i, &p)| Demonstration {
            name: format!("d{i}"),
            scene: toy_scene(p),
            trajectory: toy_trajectory(p),
            task_params: Some(vec![p]),
        })
        .collect()
}

fn tiny_train_config() -> TrainConfig {
    let mut c = TrainConfig::official();
    c.hidden = 32;
    c.latent_dim = 16;
    c.hyper_hidden = 16;
    c.epochs = 500;
    c.batch_size = 2;
    c.pixels_per_scene = 256;
    c.steps_per_demo = 20;
    c.c2f_scale = 1500.0 / 500.0;
    c.validate_every = 0;
    c.validate_after = 500;
    c.validation = tiny_infer_config();
    c
}

fn tiny_infer_config() -> InferConfig {
    let mut c = InferConfig::official();
    c.steps = 200;
    c.pixels_per_scene = 256;
    c
}

/// Trains the tiny model with `seed` and checks that scene-only inference on each training
/// scene recovers its own trajectory (< 3°) with the largest weight on its own demonstration.
fn tiny_model_round_trip(seed: u64) {
    let demos = toy_demos(&[0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    let mut cfg = tiny_train_config();
    if std::env::var("NFMP_TEST_NO_OFFSET").is_ok() {
        cfg.joint_offset = false;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t0 = std::time::Instant::now();
    let (model, report) = train(
        &demos,
        &cfg,
        &mut rng,
        &candle_core::Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    eprintln!(
        "train {:.1}s, first {:?}, last {:?}",
        t0.elapsed().as_secs_f64(),
        report.epochs[0],
        report.epochs.last()
    );
    let scenes: Vec<SceneImage> = demos.iter().map(|d| d.scene.clone()).collect();
    // The official uniform start, and the nearest-training-code start of the xtask commands.
    let mut near = tiny_infer_config();
    near.start_logit = 4.0;
    let mut inf = infer_many(&model, &scenes, &tiny_infer_config(), true, &mut rng).unwrap();
    inf.extend(infer_many(&model, &scenes, &near, false, &mut rng).unwrap());
    for (k, r) in inf.iter().enumerate() {
        let (i, d) = (k % demos.len(), &demos[k % demos.len()]);
        let err = mean_joint_error_deg(&r.trajectory, &d.trajectory).unwrap();
        let best = r
            .weights
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0;
        eprintln!("scene {i}: err {err:.2} deg, weights {:?}", r.weights);
        // The trajectories differ by up to ~40 degrees between neighbouring demos; inference must land on the right one.
        assert!(err < 3.0, "scene {i}: {err} deg");
        assert_eq!(best, i, "scene {i}: weights {:?}", r.weights);
    }
    // Retrieval (issue 20) on the training scenes returns each scene's own demonstration.
    let got = nfmp::retrieve_nearest(&model, &demos, &scenes).unwrap();
    for (i, r) in got.iter().enumerate() {
        assert_eq!(r.index, i, "scene {i}: scene loss {}", r.scene_loss);
        assert_eq!(r.trajectory.q(), demos[i].trajectory.q());
    }
}

// Before the motion field had its joint offset, this budget (500 epochs × 2 steps) converged
// for seed 1 only (seed 2 left the motion loss high, seed 7 the scene loss); three seeds now.
// NFMP_TEST_NO_OFFSET=1 trains without the offset (the official code) for comparison.
#[test]
fn tiny_model_reproduces_training_trajectories_seed_1() {
    tiny_model_round_trip(1);
}

#[test]
fn tiny_model_reproduces_training_trajectories_seed_2() {
    tiny_model_round_trip(2);
}

#[test]
fn tiny_model_reproduces_training_trajectories_seed_7() {
    tiny_model_round_trip(7);
}

/// Mean over every pixel of ‖D_{z_0}(x)‖², the first training code's displacement.
fn first_code_displacement(model: &nfmp::NfmpModel) -> f64 {
    let c = model.config();
    let coords = nfmp::pixel_coords(c.width, c.height);
    let flat: Vec<f32> = coords.iter().flat_map(|p| p.iter().copied()).collect();
    let x = candle_core::Tensor::from_vec(flat, (1, coords.len(), 2), model.device()).unwrap();
    let z0 = model.embeddings().as_tensor().narrow(0, 0, 1).unwrap();
    let (_, a_d, _) = model.full_alphas();
    let d = model.deformation(&z0, &x, a_d).unwrap();
    d.sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap() as f64
        / coords.len() as f64
}

#[test]
fn the_template_anchor_pins_the_first_code_to_no_displacement() {
    // `TrainConfig::deform_anchor`: the first demonstration's scene is the template itself.
    let demos = toy_demos(&[0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    let train = |anchor: f64| {
        let mut cfg = tiny_train_config();
        cfg.epochs = 150;
        cfg.c2f_scale = 1500.0 / 150.0;
        cfg.validate_after = 150;
        cfg.deform_anchor = anchor;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let dev = candle_core::Device::Cpu;
        let (model, report) = nfmp::train(&demos, &cfg, &mut rng, &dev, &mut |_| {}).unwrap();
        let logged = report.epochs.last().unwrap().anchor;
        (first_code_displacement(&model), logged)
    };
    let (free, free_log) = train(0.0);
    let (anchored, anchored_log) = train(1e4);
    assert_eq!(free_log, 0.0);
    assert!(anchored_log > 0.0);
    // RMS displacement below 0.032 (a quarter pixel of the 16-pixel images, whose coordinates
    // span [−1, 1]), and a tenth of the unanchored model's mean square.
    assert!(
        anchored < 1e-3 && anchored < 0.1 * free,
        "mean ‖D_z0‖² {anchored:e} anchored, {free:e} free"
    );
}

#[test]
fn cnmp_baselines_fit_the_toy_family() {
    use nfmp::{CnmpCondition, CnmpConfig, train_cnmp};
    let demos = toy_demos(&[0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    let unseen = &toy_demos(&[0.5])[0];
    let dev = candle_core::Device::Cpu;
    for cond in [CnmpCondition::TaskParams, CnmpCondition::Image] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut cfg = CnmpConfig::new(cond);
        cfg.iterations = if cond == CnmpCondition::Image {
            2000
        } else {
            3000
        };
        cfg.image_size = 8;
        cfg.hidden = 64;
        cfg.batch = 4;
        let t0 = std::time::Instant::now();
        let model = train_cnmp(&demos, &cfg, &mut rng, &dev).unwrap();
        let train_err: f64 = demos
            .iter()
            .map(|d| mean_joint_error_deg(&model.predict(d).unwrap(), &d.trajectory).unwrap())
            .sum::<f64>()
            / demos.len() as f64;
        let test_err =
            mean_joint_error_deg(&model.predict(unseen).unwrap(), &unseen.trajectory).unwrap();
        eprintln!(
            "{cond:?}: {:.1}s train {train_err:.2} deg, unseen {test_err:.2} deg",
            t0.elapsed().as_secs_f64()
        );
        // The family spans ~46 degrees of q1 amplitude; a fit must be well inside that.
        assert!(train_err < 6.0, "{cond:?}: train {train_err}");
        if cond == CnmpCondition::TaskParams {
            assert!(test_err < 6.0, "{cond:?}: unseen {test_err}");
        }
    }
}

#[test]
fn baselines_reject_missing_task_parameters() {
    let mut demos = toy_demos(&[0.0, 1.0]);
    demos[1].task_params = None;
    let e = nfmp::fit_tp_promp(&demos, &nfmp::ProMpConfig::default()).unwrap_err();
    assert!(e.to_string().contains("d1"), "{e}");
}

#[test]
fn joint_offset_shifts_the_motion_by_exactly_its_values() {
    // Two models with the same seed (so the same weights), one with a joint offset.
    let mut cfg = nfmp::NfmpConfig::official(2, 16, 16, 3, 20);
    cfg.hidden = 8;
    cfg.latent_dim = 4;
    cfg.hyper_hidden = 4;
    let dev = candle_core::Device::Cpu;
    let plain = nfmp::NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(5), &dev).unwrap();
    cfg.joint_offset = vec![0.75, -2.25];
    let shifted = nfmp::NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(5), &dev).unwrap();
    let z = candle_core::Tensor::from_vec(
        vec![0.01f32, -0.02, 0.03, 0.0, 0.0, 0.01, 0.0, -0.01],
        (2, 4),
        &dev,
    )
    .unwrap();
    let t =
        candle_core::Tensor::from_vec(vec![-0.5f32, 0.0, 0.5, -0.25, 0.1, 0.4], (2, 3, 1), &dev)
            .unwrap();
    let a = plain.motion(&z, &t, 8.0).unwrap().to_vec3::<f32>().unwrap();
    let b = shifted
        .motion(&z, &t, 8.0)
        .unwrap()
        .to_vec3::<f32>()
        .unwrap();
    for (ra, rb) in a.iter().flatten().zip(b.iter().flatten()) {
        assert!((rb[0] - ra[0] - 0.75).abs() < 1e-6, "{ra:?} {rb:?}");
        assert!((rb[1] - ra[1] + 2.25).abs() < 1e-6, "{ra:?} {rb:?}");
    }
    // An offset of the wrong length or not finite is refused.
    cfg.joint_offset = vec![1.0];
    assert!(nfmp::NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(5), &dev).is_err());
    cfg.joint_offset = vec![1.0, f64::NAN];
    assert!(nfmp::NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(5), &dev).is_err());
}

fn tiny_model() -> nfmp::NfmpModel {
    let mut cfg = nfmp::NfmpConfig::official(2, 16, 16, 3, 20);
    cfg.hidden = 8;
    cfg.latent_dim = 4;
    cfg.hyper_hidden = 4;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    nfmp::NfmpModel::new(&cfg, &mut rng, &candle_core::Device::Cpu).unwrap()
}

#[test]
fn model_round_trips_and_rejects_wrong_files() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model();
    let p = dir.path().join("sub/m");
    model.save(&p).unwrap();
    let back = nfmp::NfmpModel::load(&p, &candle_core::Device::Cpu).unwrap();
    assert_eq!(back.config(), model.config());
    // Same generated trajectory from the same code after the round trip (bit-exact weights).
    let z = candle_core::Tensor::ones((1, 4), candle_core::DType::F32, &candle_core::Device::Cpu)
        .unwrap();
    let a = nfmp::generate(&model, &z, 0).unwrap();
    let b = nfmp::generate(&back, &z, 0).unwrap();
    assert_eq!(a, b);

    // A checkpoint of another kind.
    let other = dir.path().join("other.safetensors");
    nf_core::checkpoint::save(
        &other,
        model.varmap(),
        &serde_json::json!({"kind": "grasp-part", "config": model.config()}),
    )
    .unwrap();
    let e = nfmp::NfmpModel::load(&other, &candle_core::Device::Cpu).unwrap_err();
    assert!(
        e.to_string().contains("grasp-part") && e.to_string().contains("other.safetensors"),
        "{e}"
    );
    // Not a checkpoint at all.
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"junk").unwrap();
    std::fs::write(dir.path().join("junk.json"), b"{}").unwrap();
    assert!(matches!(
        nfmp::NfmpModel::load(&junk, &candle_core::Device::Cpu).unwrap_err(),
        Error::Model { .. }
    ));
}

#[test]
fn inference_rejects_a_scene_of_another_size() {
    let model = tiny_model();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let e = nfmp::infer(&model, &image(8, 16, 0), &tiny_infer_config(), &mut rng).unwrap_err();
    assert!(
        matches!(
            e,
            Error::ImageSize {
                width: 8,
                expected_width: 16,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn inference_rejects_a_bad_start_logit() {
    let model = tiny_model();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        let mut cfg = tiny_infer_config();
        cfg.start_logit = bad;
        let e = nfmp::infer(&model, &image(16, 16, 0), &cfg, &mut rng).unwrap_err();
        assert!(
            matches!(
                e,
                Error::NotPositive {
                    field: "inference start logit",
                    bound: ">= 0",
                    ..
                }
            ),
            "{e}"
        );
    }
}

/// The one file of a model folder with this extension, besides the manifest.
fn unit_file(dir: &std::path::Path, ext: &str) -> std::path::PathBuf {
    let found: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == ext)
                && p.file_name()
                    .is_some_and(|n| n != "manifest.json" && n != "train.json")
        })
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found[0].clone()
}

fn named(model: &nfmp::NfmpModel) -> Vec<(String, candle_core::Var)> {
    let data = model.varmap().data().lock().unwrap();
    let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn models_are_folders_and_the_older_single_file_still_loads() {
    let dev = candle_core::Device::Cpu;
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model();
    // Non-zero codes, so that a lost or zeroed table would show.
    model
        .embeddings()
        .set(&candle_core::Tensor::full(0.05f32, (3, 4), &dev).unwrap())
        .unwrap();
    let z = candle_core::Tensor::ones((1, 4), candle_core::DType::F32, &dev).unwrap();
    let truth = nfmp::generate(&model, &z, 0).unwrap();
    let folder = dir.path().join("m");
    model.save(&folder).unwrap();
    assert!(folder.join("manifest.json").is_file());
    let back = nfmp::NfmpModel::load(&folder, &dev).unwrap();
    assert_eq!(nfmp::generate(&back, &z, 0).unwrap(), truth);
    // A checkpoint written the old way: one `.safetensors` with its `.json` beside it.
    let old = dir.path().join("old.safetensors");
    nf_core::checkpoint::save(
        &old,
        model.varmap(),
        &serde_json::json!({"kind": nfmp::MODEL_KIND, "config": model.config()}),
    )
    .unwrap();
    let back = nfmp::NfmpModel::load(&old, &dev).unwrap();
    assert_eq!(nfmp::generate(&back, &z, 0).unwrap(), truth);
    assert_eq!(back.embedding_rows().unwrap()[2][3], 0.05);
}

/// Issue 18: an edited `joint_offset` in the model's config shifted every joint by the edit.
/// The config is covered by the manifest's hash now: refused, naming the file.
#[test]
fn an_edited_joint_offset_is_refused() {
    let dev = candle_core::Device::Cpu;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = nfmp::NfmpConfig::official(2, 16, 16, 3, 20);
    cfg.hidden = 8;
    cfg.latent_dim = 4;
    cfg.hyper_hidden = 4;
    cfg.joint_offset = vec![0.5, -0.25];
    let model = nfmp::NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(3), &dev).unwrap();
    let folder = dir.path().join("m");
    model.save(&folder).unwrap();
    let json = unit_file(&folder, "json");
    let text = std::fs::read_to_string(&json).unwrap();
    assert!(text.contains("0.5"), "{text}");
    // Same length (0.5 → 9.5 rad): only the hash can tell.
    let edited = text.replacen("0.5", "9.5", 1);
    assert_eq!(edited.len(), text.len());
    std::fs::write(&json, edited).unwrap();
    let err = nfmp::NfmpModel::load(&folder, &dev)
        .unwrap_err()
        .to_string();
    let name = json.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        err.contains(&name) && err.contains("manifest") && err.contains("hash"),
        "{err}"
    );
}

/// A consistent checkpoint (manifest right) whose config asks for sizes beyond the limits,
/// or other than its tensors hold, is refused before the model is built.
#[test]
fn edited_nfmp_sizes_are_refused_before_allocation() {
    let dev = candle_core::Device::Cpu;
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model();
    let good = serde_json::json!({"kind": nfmp::MODEL_KIND, "config": model.config()});
    for (field, value, expect) in [
        (
            "hidden",
            serde_json::json!(1u64 << 40),
            "more than the limit",
        ),
        ("width", serde_json::json!(100_000), "more than the limit"),
        ("hidden", serde_json::json!(16), "networks' tensors hold"),
        (
            "n_train",
            serde_json::json!(5),
            "tensor `embeddings` has shape",
        ),
        ("t_end", serde_json::json!(-1.0), "time axis"),
    ] {
        let mut env = good.clone();
        env["config"][field] = value.clone();
        let folder = dir.path().join(format!("{field}-{value}"));
        nf_core::checkpoint::save_dir(&folder, &named(&model), &env).unwrap();
        let err = nfmp::NfmpModel::load(&folder, &dev)
            .unwrap_err()
            .to_string();
        assert!(err.contains(expect), "{field} = {value}: {err}");
    }
    let folder = dir.path().join("good");
    nf_core::checkpoint::save_dir(&folder, &named(&model), &good).unwrap();
    nfmp::NfmpModel::load(&folder, &dev).unwrap();
}

/// `train nfmp`'s decision: the same configuration and seed is kept, anything else refused
/// without writing, or moved aside on restart.
#[test]
fn nfmp_training_never_overwrites_a_model() {
    use nfmp::{NfmpStart, open_for_training};
    let dev = candle_core::Device::Cpu;
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("m");
    let cfg = tiny_train_config();
    assert!(matches!(
        open_for_training(&folder, &cfg, 0, false, &dev).unwrap(),
        NfmpStart::Fresh { moved_aside: None }
    ));
    let mut model = tiny_model();
    model.set_training(nfmp::TrainingRecord {
        config: cfg.clone(),
        seed: 0,
    });
    model.save(&folder).unwrap();
    assert!(matches!(
        open_for_training(&folder, &cfg, 0, false, &dev).unwrap(),
        NfmpStart::Finished(_)
    ));
    let refused = |cfg: &TrainConfig, seed: u64| -> String {
        let err = open_for_training(&folder, cfg, seed, false, &dev)
            .unwrap_err()
            .to_string();
        assert!(err.contains(&folder.display().to_string()), "{err}");
        err
    };
    let err = refused(&cfg, 1);
    assert!(
        err.contains("`seed` is 0 in the checkpoint, 1 asked"),
        "{err}"
    );
    let mut longer = cfg.clone();
    longer.epochs = 40;
    let err = refused(&longer, 0);
    assert!(
        err.contains("config.epochs") && err.contains("is 500 in the checkpoint, 40 asked"),
        "{err}"
    );
    let weights = unit_file(&folder, "safetensors");
    let good = std::fs::read(&weights).unwrap();
    let mut bad = good.clone();
    let last = bad.len() - 1;
    bad[last] ^= 1;
    std::fs::write(&weights, &bad).unwrap();
    let err = refused(&cfg, 0);
    assert!(
        err.contains("does not load") && err.contains("hash"),
        "{err}"
    );
    assert_eq!(std::fs::read(&weights).unwrap(), bad, "nothing was written");
    std::fs::write(&weights, &good).unwrap();
    // A file of the older single-file layout is never a folder to write into.
    let old = dir.path().join("old.safetensors");
    std::fs::write(&old, b"x").unwrap();
    let err = open_for_training(&old, &cfg, 0, true, &dev)
        .unwrap_err()
        .to_string();
    assert!(err.contains("is a file"), "{err}");
    // Restart moves the model aside intact.
    let NfmpStart::Fresh {
        moved_aside: Some(aside),
    } = open_for_training(&folder, &cfg, 1, true, &dev).unwrap()
    else {
        panic!("restart must start afresh, moving the folder aside")
    };
    assert!(!folder.exists());
    let kept = nfmp::NfmpModel::load(&aside, &dev).unwrap();
    assert_eq!(kept.training().unwrap().seed, 0);
}

/// `train_until` stops at the end of the epoch whose progress call returned `false`: no further
/// epoch or validation is reported and no model comes back; a callback that never stops gets
/// one call per epoch plus one per validation and a model.
#[test]
fn train_until_stops_when_the_callback_says_so() {
    let demos = toy_demos(&[0.0, 1.0]);
    let mut cfg = tiny_train_config();
    cfg.epochs = 6;
    cfg.validate_every = 0;
    cfg.validate_after = 6;
    let dev = candle_core::Device::Cpu;
    let mut epochs_seen = Vec::new();
    let stopped = nfmp::train_until(
        &demos,
        &cfg,
        &mut ChaCha8Rng::seed_from_u64(3),
        &dev,
        &mut |p| match p {
            nfmp::Progress::Epoch(l) => {
                epochs_seen.push(l.epoch);
                l.epoch < 2
            }
            nfmp::Progress::Validation(..) => panic!("a validation after the stop"),
        },
    )
    .unwrap();
    assert!(stopped.is_none());
    assert_eq!(epochs_seen, vec![0, 1, 2]);
    let mut calls = 0;
    let done = nfmp::train_until(
        &demos,
        &cfg,
        &mut ChaCha8Rng::seed_from_u64(3),
        &dev,
        &mut |_| {
            calls += 1;
            true
        },
    )
    .unwrap();
    let (_, report) = done.expect("a run that is never stopped returns its model");
    // Six epochs and the validation at the last epoch.
    assert_eq!((calls, report.epochs.len()), (7, 6));
}

/// Mean squared difference of two images' bytes, in [0, 1] units.
fn image_mse(a: &SceneImage, b: &SceneImage) -> f64 {
    let (a, b) = (a.rgb(), b.rgb());
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2))
        .sum::<f64>()
        / a.len() as f64
}

#[test]
fn tiny_models_of_the_deformation_ablations_reproduce_their_training_scenes() {
    // Thesis Fig. 4.2 rows b and c (`SceneField::DirectLow`, `DirectHigh`): a scene field
    // generated from the code, no template. Trained briefly on the four toy demonstrations,
    // each training code must render its own scene (nearer to it than to any other training
    // scene, by a margin) and generate its own trajectory, and scene-only inference from the
    // nearest code must recover the training trajectories.
    let demos = toy_demos(&[0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
    let dev = candle_core::Device::Cpu;
    let between = (1..demos.len())
        .map(|i| image_mse(&demos[i - 1].scene, &demos[i].scene))
        .fold(f64::INFINITY, f64::min);
    for field in [nfmp::SceneField::DirectLow, nfmp::SceneField::DirectHigh] {
        let mut cfg = tiny_train_config();
        cfg.scene_field = field;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let t0 = std::time::Instant::now();
        let (model, _) = train(&demos, &cfg, &mut rng, &dev, &mut |_| {}).unwrap();
        assert_eq!(model.config().scene_field, field);
        let e = model.embeddings().as_tensor().detach();
        let trajs = nfmp::generate(&model, &e, 0).unwrap();
        for (i, d) in demos.iter().enumerate() {
            let own = nfmp::render_scene(&model, &e.narrow(0, i, 1).unwrap()).unwrap();
            let errs: Vec<f64> = demos.iter().map(|o| image_mse(&own, &o.scene)).collect();
            let traj_err = mean_joint_error_deg(&trajs[i], &d.trajectory).unwrap();
            eprintln!(
                "{field:?} ({:.1} s) scene {i}: image MSE to each training scene {errs:.4?} (neighbours {between:.4}), trajectory {traj_err:.2} deg",
                t0.elapsed().as_secs_f64()
            );
            assert!(errs[i] < 0.1 * between, "{field:?} scene {i}: {errs:?}");
            assert!(traj_err < 3.0, "{field:?} scene {i}: {traj_err} deg");
        }
        let scenes: Vec<SceneImage> = demos.iter().map(|d| d.scene.clone()).collect();
        let mut near = tiny_infer_config();
        near.start_logit = 4.0;
        for (i, r) in infer_many(&model, &scenes, &near, false, &mut rng)
            .unwrap()
            .iter()
            .enumerate()
        {
            let err = mean_joint_error_deg(&r.trajectory, &demos[i].trajectory).unwrap();
            eprintln!(
                "{field:?} inferred scene {i}: {err:.2} deg, weights {:?}",
                r.weights
            );
            assert!(err < 3.0, "{field:?} inferred scene {i}: {err} deg");
        }
    }
}
