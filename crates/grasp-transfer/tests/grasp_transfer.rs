//! End-to-end tests of grasp transfer on an analytic fixture: tori ("handles") whose signed
//! distance is known in closed form, so training data and the ground-truth grasp frame are exact.
//!
//! The fast tests train a small model for a few epochs and check the transform chain
//! (identity, perturbation, flip, collision filter, checkpoints, bad inputs) and a short
//! identity-transfer accuracy test. The long accuracy test (identity transfer to < 2 mm / 2°
//! after a longer training and with the official transfer settings; ≈ 30 s in release) is
//! `#[ignore]`d: `cargo test -p grasp-transfer --release -- --ignored identity`.

use grasp_transfer::frames::{flip_x, grasp_rotation_error, rotation_angle, translation_error};
use grasp_transfer::{
    PartDataset, PartInstance, PartModel, TrainConfig, TransferConfig, train, transfer,
    validate_cloud,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An analytic "mug": a capped cylinder (axis z, radius `body`, half-height 0.45) with a torus
/// handle in the xz-plane on its +x side (major radius `big`, tube radius `small`), in
/// unit-sphere units. The signed distance is the min of the two exact SDFs.
struct Torus {
    big: f64,
    small: f64,
    body: f64,
}

impl Torus {
    fn sdf_body(&self, p: &Point3<f64>) -> f64 {
        let dx = (p.x * p.x + p.y * p.y).sqrt() - self.body;
        let dz = p.z.abs() - 0.45;
        dx.max(dz).min(0.0) + (dx.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt()
    }

    fn sdf_handle(&self, p: &Point3<f64>) -> f64 {
        let x = p.x - self.body;
        let q = (x * x + p.z * p.z).sqrt() - self.big;
        (q * q + p.y * p.y).sqrt() - self.small
    }

    fn sdf(&self, p: &Point3<f64>) -> f64 {
        self.sdf_body(p).min(self.sdf_handle(p))
    }

    fn surface(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<Point3<f64>> {
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let p = if rng.random_range(0.0..1.0) < 0.5 {
                let u = rng.random_range(0.0..std::f64::consts::TAU);
                let v = rng.random_range(0.0..std::f64::consts::TAU);
                let rr = self.big + self.small * v.cos();
                Point3::new(self.body + rr * u.cos(), self.small * v.sin(), rr * u.sin())
            } else if rng.random_range(0.0..1.0) < 0.8 {
                let u = rng.random_range(0.0..std::f64::consts::TAU);
                Point3::new(
                    self.body * u.cos(),
                    self.body * u.sin(),
                    rng.random_range(-0.45..0.45),
                )
            } else {
                let r = self.body * rng.random_range(0.0f64..1.0).sqrt();
                let u = rng.random_range(0.0..std::f64::consts::TAU);
                let z = if rng.random_range(0.0..1.0) < 0.5 {
                    0.45
                } else {
                    -0.45
                };
                Point3::new(r * u.cos(), r * u.sin(), z)
            };
            // Keep only points on the union's boundary.
            if self.sdf_body(&p) > -1e-9 && self.sdf_handle(&p) > -1e-9 {
                out.push(p);
            }
        }
        out
    }

    /// The grasp frame on the outer point of the handle: approach +x, fingers (z) across the
    /// tube (along the world y).
    fn part_frame(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.body + self.big, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        )
    }

    /// Training instance in the part frame.
    fn instance(&self, rng: &mut ChaCha8Rng) -> PartInstance {
        let frame_inv = self.part_frame().inverse();
        let surface: Vec<[f32; 3]> = self
            .surface(4000, rng)
            .iter()
            .map(|p| to_f32(&(frame_inv * p)))
            .collect();
        let mut sdf_points = Vec::new();
        let mut sdf_values = Vec::new();
        for (k, p) in self.surface(3000, rng).iter().enumerate() {
            let sigma = if k % 2 == 0 { 0.02 } else { 0.1 };
            let q = Point3::new(
                p.x + gauss(rng) * sigma,
                p.y + gauss(rng) * sigma,
                p.z + gauss(rng) * sigma,
            );
            sdf_points.push(to_f32(&(frame_inv * q)));
            sdf_values.push(self.sdf(&q) as f32);
        }
        PartInstance {
            surface,
            sdf_points,
            sdf_values,
        }
    }
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn to_f32(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn tori(n: usize) -> Vec<Torus> {
    (0..n)
        .map(|i| Torus {
            big: 0.25 - 0.01 * i as f64,
            small: 0.06 + 0.005 * (i % 3) as f64,
            body: 0.35 + 0.01 * (i % 4) as f64,
        })
        .collect()
}

fn dataset(n: usize) -> PartDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    PartDataset::new(tori(n).iter().map(|t| t.instance(&mut rng)).collect()).unwrap()
}

fn small_config(epochs: usize) -> TrainConfig {
    let mut c = TrainConfig::smoke();
    c.instances = 4;
    c.batch_size = 4;
    c.epochs = epochs;
    c.samples_per_instance = 400;
    c
}

/// World placement of the object: 10 cm per unit, moved and turned.
fn world_from_object() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.4, -0.1, 0.2),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.3, 0.5)),
    )
}

/// Cloud of torus 0 in the world (metres) and its true grasp frame.
fn world_cloud(world_from_object: &Isometry3<f64>) -> (Vec<Point3<f64>>, Isometry3<f64>) {
    let t = &tori(1)[0];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let unit = 0.1;
    let cloud = t
        .surface(3000, &mut rng)
        .iter()
        .map(|p| world_from_object * Point3::from(p.coords * unit))
        .collect();
    let f = t.part_frame();
    let frame = world_from_object
        * Isometry3::from_parts(Translation3::from(f.translation.vector * unit), f.rotation);
    (cloud, frame)
}

/// One small model trained once for all fast tests.
fn shared_model() -> &'static PartModel {
    static MODEL: std::sync::OnceLock<PartModel> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| trained(SHARED_EPOCHS))
}

const SHARED_EPOCHS: usize = 150;

fn trained(epochs: usize) -> PartModel {
    let cfg = small_config(epochs);
    let mut model = PartModel::new("torus", &cfg, &candle_core::Device::Cpu).unwrap();
    train(&mut model, &dataset(4), None, &mut |_| true).unwrap();
    model
}

fn fast_transfer() -> TransferConfig {
    let mut c = TransferConfig::smoke();
    c.restarts = 12;
    c.steps = 40;
    c.filter_collisions = false;
    c
}

#[test]
fn training_reduces_the_loss_and_keeps_poses_finite() {
    // The shared model's run: SHARED_EPOCHS epochs, one step each. The SDF term sits near its
    // initial plateau until the coarse-to-fine bands are open (half the run), then must fall
    // well below it (measured: ≈ 56 → ≈ 17).
    let model = shared_model();
    let losses: Vec<f64> = model.history.iter().map(|s| s.sdf).collect();
    assert_eq!(losses.len(), SHARED_EPOCHS);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (first, last) = (mean(&losses[..5]), mean(&losses[SHARED_EPOCHS - 5..]));
    assert!(last < 0.5 * first, "sdf loss {first} → {last}");
    assert!(model.history.iter().all(|s| s.loss.is_finite()));
    let poses = model.poses().unwrap();
    assert!(
        poses
            .iter()
            .all(|p| p.translation.iter().all(|v| v.is_finite())
                && p.scale.iter().all(|v| v.is_finite() && *v > 0.0))
    );
    assert!(
        model
            .canonical_from_grasp()
            .unwrap()
            .translation
            .vector
            .norm()
            < 0.5
    );
}

#[test]
fn perturbed_cloud_gives_the_perturbed_grasp() {
    // A known SE(3) perturbation of the cloud and the candidate is recovered.
    let model = shared_model();
    let cfg = fast_transfer();
    let w = world_from_object();
    let (cloud, frame) = world_cloud(&w);
    let g0 = transfer(model, &cloud, &[frame], &cfg).unwrap().grasps[0].world_from_gripper;
    eprintln!(
        "smoke model on its own object: {:.1} mm, {:.1} deg",
        translation_error(&g0, &frame) * 1e3,
        grasp_rotation_error(&g0, &frame).to_degrees()
    );
    // Even the smoke-sized model lands near the demonstrated grasp (strict bound: long test).
    assert!(
        translation_error(&g0, &frame) < 0.01
            && grasp_rotation_error(&g0, &frame) < 10f64.to_radians()
    );
    let t = Isometry3::from_parts(
        Translation3::new(-0.2, 0.3, 0.05),
        UnitQuaternion::from_scaled_axis(Vector3::new(-0.7, 0.4, 1.1)),
    );
    let cloud_t: Vec<Point3<f64>> = cloud.iter().map(|p| t * p).collect();
    let g1 = transfer(model, &cloud_t, &[t * frame], &cfg)
        .unwrap()
        .grasps[0]
        .world_from_gripper;
    // Independent truth: the perturbed cloud's grasp frame is t · frame; the fit must recover
    // it as well as it recovers `frame` on the unperturbed cloud.
    let truth = t * frame;
    assert!(
        translation_error(&g1, &truth) < 0.01
            && grasp_rotation_error(&g1, &truth) < 10f64.to_radians(),
        "{:.2} mm, {:.2} deg from the moved truth",
        translation_error(&g1, &truth) * 1e3,
        grasp_rotation_error(&g1, &truth).to_degrees()
    );
    // Equivariance of the chain: moving cloud and candidate by t moves the grasp by t, up to
    // what differs between the two fits (the free-space samples are drawn in the normalised
    // cloud's axis-aligned box, which does not move with the cloud).
    let expect = t * g0;
    assert!(
        translation_error(&g1, &expect) < 0.005
            && grasp_rotation_error(&g1, &expect) < 10f64.to_radians(),
        "{:.2} mm, {:.2} deg from t · g0",
        translation_error(&g1, &expect) * 1e3,
        grasp_rotation_error(&g1, &expect).to_degrees()
    );
}

#[test]
fn flipped_candidate_gives_the_same_grasp_modulo_symmetry() {
    let model = shared_model();
    let cfg = fast_transfer();
    let (cloud, frame) = world_cloud(&world_from_object());
    let a = transfer(model, &cloud, &[frame], &cfg).unwrap();
    let b = transfer(model, &cloud, &[frame * flip_x()], &cfg).unwrap();
    let (ga, gb) = (
        a.grasps[0].world_from_gripper,
        b.grasps[0].world_from_gripper,
    );
    // Independent truth, without the symmetry: each result keeps its candidate's orientation
    // (a flipped hypothesis is flipped back), so `a` is near `frame` and `b` near `frame · F`.
    let fb = frame * flip_x();
    for (g, truth, name) in [(&ga, &frame, "as given"), (&gb, &fb, "flipped")] {
        let (te, re) = (translation_error(g, truth), rotation_angle(g, truth));
        assert!(
            te < 0.01 && re < 10f64.to_radians(),
            "{name}: {:.2} mm, {:.2} deg from its candidate's truth",
            te * 1e3,
            re.to_degrees()
        );
    }
    // And the two are the same grasp up to the gripper's symmetry.
    assert!(
        translation_error(&ga, &gb) < 0.005 && grasp_rotation_error(&ga, &gb) < 10f64.to_radians(),
        "{:.2} mm, {:.2} deg apart",
        translation_error(&ga, &gb) * 1e3,
        grasp_rotation_error(&ga, &gb).to_degrees()
    );
}

fn values(t: &candle_core::Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn checkpoint_round_trip_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model");
    let dev = candle_core::Device::Cpu;
    let cfg = small_config(6);
    let ds = dataset(4);
    // Stop after 3 epochs (checkpointed on stop).
    let mut model = PartModel::new("torus", &cfg, &dev).unwrap();
    train(&mut model, &ds, Some(&path), &mut |s| s.epoch < 2).unwrap();
    assert_eq!(model.epochs_done, 3);
    // Round trip: every variable bit-identical, history and epoch count kept.
    let mut resumed = grasp_transfer::load_model(&path, &dev).unwrap();
    assert_eq!(resumed.epochs_done, 3);
    let first = grasp_transfer::TrainingRun {
        first_epoch: 0,
        epochs: 3,
        label: model.run_label.clone(),
    };
    assert_eq!(resumed.runs, vec![first.clone()]);
    // (Losses pass through JSON: equal to ~1e-15 relative, serde_json's float parsing.)
    let same_history = |a: &[grasp_transfer::EpochStats], b: &[grasp_transfer::EpochStats]| {
        a.len() == b.len()
            && a.iter().zip(b).all(|(x, y)| {
                x.epoch == y.epoch
                    && [(x.loss, y.loss), (x.sdf, y.sdf), (x.latent, y.latent)]
                        .iter()
                        .all(|(p, q)| (p - q).abs() <= 1e-12 * q.abs().max(1.0))
            })
    };
    assert!(same_history(&resumed.history, &model.history));
    let (a, b) = (model.net.named_vars(), resumed.net.named_vars());
    assert_eq!(a.len(), b.len());
    for ((na, va), (nb, vb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert_eq!(values(va.as_tensor()), values(vb.as_tensor()), "{na}");
    }
    for (x, y) in [
        (&model.latents, &resumed.latents),
        (&model.twists, &resumed.twists),
        (&model.scales, &resumed.scales),
    ] {
        assert_eq!(values(x.as_tensor()), values(y.as_tensor()));
    }
    // Resuming continues at epoch 3 and loses no finished epoch. Independent truth: a straight
    // 6-epoch run of a second model. The samples depend only on the seed and the epoch (one RNG
    // per epoch) and the checkpoint holds the weights and the complete optimiser state
    // (moments, step counts), so the resumed run must make exactly the same updates: epochs
    // 3..6 bit-identical losses and, at the end, bit-identical variables. With the moments
    // restarted on resume, epoch 3's loss would still agree (it is computed before the first
    // resumed update) but epochs 4 and 5 and the final weights would not.
    resumed.run_label = "second stretch".into();
    let mut seen = Vec::new();
    train(&mut resumed, &ds, Some(&path), &mut |s| {
        seen.push(s.epoch);
        true
    })
    .unwrap();
    assert_eq!(seen, vec![3, 4, 5]);
    assert_eq!(resumed.history.len(), 6);
    // Both stretches are recorded and survive the checkpoint.
    let second = grasp_transfer::TrainingRun {
        first_epoch: 3,
        epochs: 3,
        label: "second stretch".into(),
    };
    assert_eq!(resumed.runs, vec![first.clone(), second.clone()]);
    assert_eq!(
        grasp_transfer::load_model(&path, &dev).unwrap().runs,
        vec![first, second]
    );
    assert!(same_history(&resumed.history[..3], &model.history));
    let mut straight = PartModel::new("torus", &cfg, &dev).unwrap();
    train(&mut straight, &ds, None, &mut |_| true).unwrap();
    assert!(same_history(&resumed.history[..3], &straight.history[..3]));
    for (r, s) in resumed.history[3..].iter().zip(&straight.history[3..]) {
        assert_eq!(r.epoch, s.epoch);
        assert_eq!(
            [r.loss, r.sdf, r.latent, r.translation].map(f64::to_bits),
            [s.loss, s.sdf, s.latent, s.translation].map(f64::to_bits),
            "epoch {}: resumed {r:?}, straight {s:?}",
            r.epoch
        );
    }
    let bits =
        |t: &candle_core::Tensor| -> Vec<u32> { values(t).iter().map(|x| x.to_bits()).collect() };
    let (a, b) = (straight.net.named_vars(), resumed.net.named_vars());
    for ((na, va), (_, vb)) in a.iter().zip(&b) {
        assert_eq!(
            bits(va.as_tensor()),
            bits(vb.as_tensor()),
            "{na} after 6 epochs"
        );
    }
    for (x, y, name) in [
        (&straight.latents, &resumed.latents, "latents"),
        (&straight.twists, &resumed.twists, "twists"),
        (&straight.scales, &resumed.scales, "scales"),
    ] {
        assert_eq!(
            bits(x.as_tensor()),
            bits(y.as_tensor()),
            "{name} after 6 epochs"
        );
    }
    let s3 = straight.history[3].loss;
    // A fresh model would not give that loss (the check above can fail).
    let fresh = straight.history[0].loss;
    assert!((fresh - s3).abs() > 1e-3 * s3.abs(), "{fresh} vs {s3}");
    assert_eq!(
        grasp_transfer::load_model(&path, &dev).unwrap().epochs_done,
        6
    );

    // The description is covered by the manifest's hash: one edited byte is refused, naming
    // the file, before anything is built from it.
    let json = config_file(&path);
    let good = std::fs::read(&json).unwrap();
    let envelope: serde_json::Value = serde_json::from_slice(&good).unwrap();
    let mut edited = envelope.clone();
    edited["optimiser"]["rest"]["vars"][0]["shape"] = serde_json::json!([1]);
    std::fs::write(&json, serde_json::to_vec_pretty(&edited).unwrap()).unwrap();
    let err = grasp_transfer::load_model(&path, &dev)
        .err()
        .unwrap()
        .to_string();
    let name = json.file_name().unwrap().to_string_lossy().into_owned();
    assert!(err.contains(&name) && err.contains("manifest"), "{err}");
    std::fs::write(&json, &good).unwrap();
    // A consistent checkpoint (manifest and hashes right) whose optimiser state does not
    // match its tensors is refused, naming the tensor, before the model is built.
    let crafted = dir.path().join("crafted");
    nf_core::checkpoint::save_dir(&crafted, &stored_vars(&path), &edited).unwrap();
    let err = grasp_transfer::load_model(&crafted, &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("optimiser.rest.0.m"), "{err}");

    // A checkpoint of the layout before model folders (the pair `model.safetensors` +
    // `model.json`, description version 3 with the optimiser state) still loads, optimiser
    // included, and training accepts it as the finished model it is.
    let v3 = dir.path().join("v3");
    std::fs::create_dir_all(&v3).unwrap();
    nf_core::checkpoint::save_vars(
        &v3.join("model.safetensors"),
        &stored_vars(&path),
        &envelope,
    )
    .unwrap();
    let from_v3 = grasp_transfer::load_model(&v3, &dev).unwrap();
    assert_eq!(from_v3.epochs_done, 6);
    assert_eq!(model_bits(&from_v3), model_bits(&resumed));
    assert_eq!(
        grasp_transfer::open_for_training(&v3, "torus", &cfg, false, &dev)
            .unwrap()
            .start,
        grasp_transfer::Start::Finished
    );

    // A checkpoint of the previous version (2: no optimiser state) still loads, weights,
    // epochs and history intact (a tracing warning says the moments restart).
    let v2 = dir.path().join("v2");
    std::fs::create_dir_all(&v2).unwrap();
    let mut description = envelope.clone();
    description["version"] = serde_json::json!(2);
    description.as_object_mut().unwrap().remove("optimiser");
    let mut named = resumed.net.named_vars();
    named.push(("latents".into(), resumed.latents.clone()));
    named.push(("twists".into(), resumed.twists.clone()));
    named.push(("scales".into(), resumed.scales.clone()));
    nf_core::checkpoint::save_vars(&v2.join("model.safetensors"), &named, &description).unwrap();
    let from_v2 = grasp_transfer::load_model(&v2, &dev).unwrap();
    assert_eq!(from_v2.epochs_done, 6);
    assert!(same_history(&from_v2.history, &resumed.history));
    for ((na, va), (_, vb)) in from_v2
        .net
        .named_vars()
        .iter()
        .zip(&resumed.net.named_vars())
    {
        assert_eq!(
            bits(va.as_tensor()),
            bits(vb.as_tensor()),
            "{na} from version 2"
        );
    }

    let msg = |p: &std::path::Path| {
        grasp_transfer::load_model(p, &dev)
            .err()
            .unwrap()
            .to_string()
    };
    // A genuine nf-core checkpoint of another model kind is refused, naming both kinds.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    let v = candle_core::Var::zeros(3, candle_core::DType::F32, &dev).unwrap();
    nf_core::checkpoint::save_vars(
        &other.join("model.safetensors"),
        &[("w", v)],
        &serde_json::json!({"kind": "nfmp-image", "config": {}}),
    )
    .unwrap();
    let err = msg(&other);
    assert!(
        err.contains("not a grasp-transfer part model")
            && err.contains("`nfmp-image`")
            && err.contains(grasp_transfer::MODEL_KIND),
        "{err}"
    );
    // A description that is no nf-core checkpoint at all.
    let wrong = dir.path().join("wrong");
    std::fs::create_dir_all(&wrong).unwrap();
    std::fs::write(wrong.join("model.json"), br#"{"kind":"nfmp-model"}"#).unwrap();
    let err = msg(&wrong);
    assert!(err.contains("not a grasp-transfer part model"), "{err}");
    // This crate's former (version 1) format is named as such.
    let old = dir.path().join("old");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::write(
        old.join("model.json"),
        format!(r#"{{"kind":"{}","version":1}}"#, grasp_transfer::MODEL_KIND),
    )
    .unwrap();
    assert!(msg(&old).contains("pre-nf-core"), "{}", msg(&old));
    // A folder without a model.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(msg(&empty).contains("no `model.json`"), "{}", msg(&empty));
    // Damaged weights are refused and the file named.
    let weights = weights_file(&path);
    std::fs::write(&weights, b"not safetensors").unwrap();
    let err = msg(&path);
    let name = weights.file_name().unwrap().to_string_lossy().into_owned();
    assert!(err.contains(&name) && err.contains("bytes"), "{err}");
}

/// The one file of a model folder with this extension (`json`: the config; `safetensors`: the
/// weights), besides the manifest.
fn unit_file(dir: &std::path::Path, ext: &str) -> std::path::PathBuf {
    let found: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == ext)
                && p.file_name().is_some_and(|n| n != "manifest.json")
        })
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found[0].clone()
}

fn config_file(dir: &std::path::Path) -> std::path::PathBuf {
    unit_file(dir, "json")
}

fn weights_file(dir: &std::path::Path) -> std::path::PathBuf {
    unit_file(dir, "safetensors")
}

/// Every tensor of a model folder's weights file, as variables.
fn stored_vars(dir: &std::path::Path) -> Vec<(String, candle_core::Var)> {
    let tensors =
        candle_core::safetensors::load(weights_file(dir), &candle_core::Device::Cpu).unwrap();
    let mut v: Vec<_> = tensors
        .into_iter()
        .map(|(k, t)| (k, candle_core::Var::from_tensor(&t).unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn collinear_clouds_are_refused_planar_ones_are_not() {
    // Issue 18: 60 collinear points (a 12 cm segment, a plausible object extent) got 3 grasps.
    let cfg = TransferConfig::smoke();
    let dir = Vector3::new(0.6, -0.3, 0.2).normalize();
    let line: Vec<Point3<f64>> = (0..60)
        .map(|i| Point3::new(0.4, 0.1, 0.2) + dir * (0.002 * f64::from(i)))
        .collect();
    let msg = validate_cloud(&line, &cfg).unwrap_err().to_string();
    assert!(msg.contains("on one line"), "{msg}");
    let plane: Vec<Point3<f64>> = (0..60)
        .map(|i| Point3::new(0.01 * f64::from(i % 8), 0.01 * f64::from(i / 8), 0.3))
        .collect();
    // A view of one flat face is planar and stays accepted, as does an object's cloud.
    validate_cloud(&plane, &cfg).unwrap();
    let (cloud, _) = world_cloud(&world_from_object());
    validate_cloud(&cloud, &cfg).unwrap();
}

#[test]
fn bad_clouds_are_refused_with_clear_errors() {
    let model = shared_model();
    let cfg = fast_transfer();
    let (cloud, frame) = world_cloud(&world_from_object());
    let err = |c: &[Point3<f64>]| {
        transfer(model, c, &[frame], &cfg)
            .err()
            .unwrap()
            .to_string()
    };
    assert!(err(&[]).contains("0 points"), "{}", err(&[]));
    assert!(err(&cloud[..10]).contains("10 points"));
    let mut nan = cloud.clone();
    nan[5].y = f64::NAN;
    assert!(err(&nan).contains("point 5"), "{}", err(&nan));
    let mm: Vec<Point3<f64>> = cloud
        .iter()
        .map(|p| Point3::from(p.coords * 1000.0))
        .collect();
    assert!(err(&mm).contains("millimetres"), "{}", err(&mm));
    let tiny: Vec<Point3<f64>> = cloud
        .iter()
        .map(|p| Point3::from(p.coords * 1e-4))
        .collect();
    assert!(err(&tiny).contains("extent"), "{}", err(&tiny));
}

#[test]
fn identity_transfer_of_the_shared_model_is_accurate() {
    // The short accuracy test that every `cargo test` runs: the shared smoke-sized model on
    // its own training object 0, from the exact demonstrated frame, with the fast settings.
    // Independent truth: the torus' analytic part frame.
    let model = shared_model();
    let (cloud, frame) = world_cloud(&world_from_object());
    let r = transfer(model, &cloud, &[frame], &fast_transfer()).unwrap();
    let g = r.grasps[0].world_from_gripper;
    let (te, re) = (
        translation_error(&g, &frame),
        grasp_rotation_error(&g, &frame),
    );
    eprintln!(
        "short identity transfer: {:.2} mm, {:.2} deg",
        te * 1e3,
        re.to_degrees()
    );
    assert!(
        te < SHORT_IDENTITY_MM * 1e-3 && re < SHORT_IDENTITY_DEG.to_radians(),
        "{:.2} mm, {:.2} deg",
        te * 1e3,
        re.to_degrees()
    );
}

/// Bounds of the short identity test (the long one: 2 mm, 2°).
const SHORT_IDENTITY_MM: f64 = 5.0;
const SHORT_IDENTITY_DEG: f64 = 5.0;

#[test]
fn collision_filter_removes_the_grasps_whose_open_hand_holds_points() {
    // Known answer: the filter acts after the fit, on the ranked list, so with the same seed
    // the filtered list keeps every grasp of the unfiltered one whose open hand contains no
    // observed point (counted independently here with the gripper's box test), in the same
    // order, and returns no grasp that holds one. A point put inside the palm of the best
    // grasp makes grasps there collide. (A colliding grasp's near-duplicates, dropped from the
    // unfiltered list, may take its place in the filtered one, so the lists need not be equal.)
    let model = shared_model();
    let (mut cloud, frame) = world_cloud(&world_from_object());
    let mut cfg = fast_transfer();
    cfg.top_k = 1000;
    let first = transfer(model, &cloud, &[frame], &cfg).unwrap();
    let best = first.grasps[0].world_from_gripper;
    // 7 cm behind the fingertips, in the palm box (see `gripper.rs`' test).
    cloud.push(best * Point3::new(-0.07, 0.0, 0.0));
    let open = transfer(model, &cloud, &[frame], &cfg).unwrap();
    cfg.filter_collisions = true;
    let filtered = transfer(model, &cloud, &[frame], &cfg).unwrap();
    let colliding = |g: &Isometry3<f64>| grasp_transfer::gripper::colliding_points(g, &cloud);
    let open_frames: Vec<Isometry3<f64>> =
        open.grasps.iter().map(|g| g.world_from_gripper).collect();
    let expected: Vec<&Isometry3<f64>> = open_frames.iter().filter(|g| colliding(g) == 0).collect();
    let removed = open_frames.len() - expected.len();
    assert!(
        removed >= 1,
        "no grasp collided; the test would check nothing"
    );
    assert!(filtered.removed_for_collision >= removed);
    assert!(
        filtered
            .grasps
            .iter()
            .all(|g| colliding(&g.world_from_gripper) == 0 && g.colliding_points == Some(0))
    );
    // Every collision-free grasp of the unfiltered list is kept, in order.
    let mut it = filtered.grasps.iter();
    for e in expected {
        assert!(
            it.any(|g| translation_error(&g.world_from_gripper, e) < 1e-9),
            "a collision-free grasp was dropped"
        );
    }
}

#[test]
#[ignore = "long: ≈ 30 s in release, minutes in debug; run with --ignored"]
fn identity_transfer_recovers_the_demonstrated_grasp() {
    let mut cfg = TrainConfig::quick();
    cfg.instances = 8;
    cfg.batch_size = 8;
    cfg.epochs = 300;
    let mut model = PartModel::new("torus", &cfg, &candle_core::Device::Cpu).unwrap();
    train(&mut model, &dataset(8), None, &mut |_| true).unwrap();
    let (cloud, frame) = world_cloud(&world_from_object());
    // The official transfer settings (32 hypotheses, 100 steps, 500 + 500 points); with the
    // cheaper quick settings the error sits at the bound (measured 1.7 mm / 1.8° and
    // 1.2 mm / 2.3° on two builds whose float order differs).
    let mut tc = TransferConfig::full();
    tc.filter_collisions = false;
    let r = transfer(&model, &cloud, &[frame], &tc).unwrap();
    let g = r.grasps[0].world_from_gripper;
    let (te, re) = (
        translation_error(&g, &frame),
        grasp_rotation_error(&g, &frame),
    );
    eprintln!(
        "identity transfer: {:.2} mm, {:.2} deg",
        te * 1e3,
        re.to_degrees()
    );
    assert!(te < 0.002 && re < 2f64.to_radians());
}

/// Bit patterns of every variable of a model (network, latents, twists, scales).
fn model_bits(m: &PartModel) -> Vec<(String, Vec<u32>)> {
    let mut v: Vec<(String, Vec<u32>)> = m
        .net
        .named_vars()
        .iter()
        .map(|(n, v)| {
            (
                n.clone(),
                values(v.as_tensor()).iter().map(|x| x.to_bits()).collect(),
            )
        })
        .collect();
    for (n, t) in [
        ("latents", &m.latents),
        ("twists", &m.twists),
        ("scales", &m.scales),
    ] {
        v.push((
            n.into(),
            values(t.as_tensor()).iter().map(|x| x.to_bits()).collect(),
        ));
    }
    v
}

/// Every file of a folder with its bytes: "nothing was written" is this before == after.
fn snapshot(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// The reproductions of issue 18's first group, at the level of the decision `train` makes
/// (`open_for_training`; before it, xtask's `train_part` retrained from epoch 0 over a
/// checkpoint that did not load, overwrote one of another configuration, and resumed another
/// part's checkpoint under its name).
#[test]
fn checkpoints_in_the_way_are_refused_and_never_overwritten() {
    use grasp_transfer::{Error, Start, open_for_training};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rim");
    let dev = candle_core::Device::Cpu;
    let cfg = small_config(4);
    let ds = dataset(4);
    let opened = open_for_training(&dir, "torus", &cfg, false, &dev).unwrap();
    assert_eq!(opened.start, Start::Fresh);
    let mut model = opened.model;
    train(&mut model, &ds, Some(&dir), &mut |_| true).unwrap();
    let trained = model_bits(&model);
    let refused = |name: &str, c: &TrainConfig| -> String {
        let before = snapshot(&dir);
        let err = match open_for_training(&dir, name, c, false, &dev) {
            Err(e @ Error::CheckpointInTheWay { .. }) => e.to_string(),
            Err(e) => panic!("expected a refusal, got {e}"),
            Ok(o) => panic!("expected a refusal, got {:?}", o.start),
        };
        assert!(err.contains(&dir.display().to_string()), "{err}");
        assert_eq!(snapshot(&dir), before, "the folder changed: {err}");
        err
    };

    // Same part and configuration, finished: nothing to do.
    let again = open_for_training(&dir, "torus", &cfg, false, &dev).unwrap();
    assert_eq!(again.start, Start::Finished);
    assert_eq!(model_bits(&again.model), trained);

    // One flipped byte in the weights, then in the config: refused, naming the file.
    for file in [weights_file(&dir), config_file(&dir)] {
        let good = std::fs::read(&file).unwrap();
        let mut bad = good.clone();
        let at = bad.len() / 2;
        bad[at] ^= 0x01;
        std::fs::write(&file, &bad).unwrap();
        let err = refused("torus", &cfg);
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            err.contains("does not load") && err.contains(&name) && err.contains("hash"),
            "{err}"
        );
        std::fs::write(&file, &good).unwrap();
    }

    // Another part: refused, naming the field and both values.
    let err = refused("handle", &cfg);
    assert!(
        err.contains("`name`") && err.contains("\"torus\"") && err.contains("\"handle\""),
        "{err}"
    );
    // Another seed, fewer epochs: another configuration.
    let mut other = cfg.clone();
    other.seed = 1;
    let err = refused("torus", &other);
    assert!(
        err.contains("train_config.seed") && err.contains("is 0 in the checkpoint, 1 asked"),
        "{err}"
    );
    let err = refused("torus", &small_config(3));
    assert!(
        err.contains("train_config.epochs") && err.contains("4") && err.contains("3"),
        "{err}"
    );
    // A folder of files that are no checkpoint is not written either.
    let foreign = tmp.path().join("data");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("points.csv"), b"0,0,0\n").unwrap();
    let err = open_for_training(&foreign, "torus", &cfg, false, &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("points.csv") && err.contains("no checkpoint"),
        "{err}"
    );

    // A crash between the weights' and the config's rename: the previous model stays.
    let mut extra = grasp_transfer::load_model(&dir, &dev).unwrap();
    extra.epochs_done = 99;
    let err = grasp_transfer::save_model_with_faults(&extra, &dir, &mut |s| {
        if s == nf_core::checkpoint::CommitStep::Weights {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    })
    .unwrap_err();
    assert!(err.to_string().contains("interrupted"), "{err}");
    let after = open_for_training(&dir, "torus", &cfg, false, &dev).unwrap();
    assert_eq!(after.start, Start::Finished);
    assert_eq!(after.model.epochs_done, 4);
    assert_eq!(model_bits(&after.model), trained);

    // More epochs than the finished model had: training continues from epoch 4, keeping the
    // 4-epoch schedule, and the continued model is saved as such.
    let ext = open_for_training(&dir, "torus", &small_config(6), false, &dev).unwrap();
    assert_eq!(ext.start, Start::Extend { from: 4 });
    let mut ext = ext.model;
    assert_eq!(ext.schedule_epochs, Some(4));
    let mut seen = vec![];
    train(&mut ext, &ds, Some(&dir), &mut |s| {
        seen.push(s.epoch);
        true
    })
    .unwrap();
    assert_eq!(seen, [4, 5]);
    let loaded = grasp_transfer::load_model(&dir, &dev).unwrap();
    assert_eq!((loaded.epochs_done, loaded.schedule_epochs), (6, Some(4)));
    assert_eq!(
        open_for_training(&dir, "torus", &small_config(6), false, &dev)
            .unwrap()
            .start,
        Start::Finished
    );

    // Restart: the old folder is moved aside intact, training starts afresh.
    let before = snapshot(&dir);
    let fresh = open_for_training(&dir, "handle", &other, true, &dev).unwrap();
    assert_eq!(fresh.start, Start::Fresh);
    let aside = fresh.moved_aside.unwrap();
    assert!(
        aside
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("rim.old-"),
        "{aside:?}"
    );
    assert!(!dir.exists());
    assert_eq!(snapshot(&aside), before);
    assert_eq!(
        grasp_transfer::load_model(&aside, &dev)
            .unwrap()
            .epochs_done,
        6
    );
}

/// A consistent checkpoint (manifest and hashes right) whose description asks for sizes
/// beyond the limits, or other than its tensors hold, is refused before the model is built.
#[test]
fn edited_sizes_are_refused_before_allocation() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("m");
    let dev = candle_core::Device::Cpu;
    let model = PartModel::new("torus", &small_config(2), &dev).unwrap();
    grasp_transfer::save_model(&model, &dir).unwrap();
    let description: serde_json::Value =
        serde_json::from_slice(&std::fs::read(config_file(&dir)).unwrap()).unwrap();
    let vars = stored_vars(&dir);
    for (field, value, expect) in [
        ("hidden", 1usize << 40, "more than the limit"),
        ("hyper_hidden", 1 << 20, "more than the limit"),
        ("hidden", 64, "hypernetwork's tensors hold"),
        ("latent_dim", 8, "tensor `latents` has shape"),
    ] {
        let mut d = description.clone();
        d["train_config"]["model"][field] = serde_json::json!(value);
        let crafted = tmp.path().join(format!("{field}-{value}"));
        nf_core::checkpoint::save_dir(&crafted, &vars, &d).unwrap();
        let err = grasp_transfer::load_model(&crafted, &dev)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains(expect), "{field} = {value}: {err}");
    }
    let mut d = description.clone();
    d["train_config"]["instances"] = serde_json::json!(1u64 << 50);
    let crafted = tmp.path().join("instances");
    nf_core::checkpoint::save_dir(&crafted, &vars, &d).unwrap();
    let err = grasp_transfer::load_model(&crafted, &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("instances") && err.contains("limit"), "{err}");
    // The untouched description loads.
    grasp_transfer::load_model(&dir, &dev).unwrap();
}

/// Kills at random moments of training (simulated at every kind of commit step, including
/// between the renames) never lose the previous checkpoint: the restarted run resumes from
/// the last committed epoch and ends bit-identical to an uninterrupted run.
#[test]
fn crashes_at_random_commit_steps_resume_to_the_same_model() {
    use grasp_transfer::{Start, open_for_training, train_with_faults};
    use nf_core::checkpoint::CommitStep;
    use std::ops::ControlFlow;
    let dev = candle_core::Device::Cpu;
    let mut cfg = small_config(3);
    cfg.checkpoint_every = 1;
    let ds = dataset(4);
    let mut straight = PartModel::new("torus", &cfg, &dev).unwrap();
    train(&mut straight, &ds, None, &mut |_| true).unwrap();
    let truth = model_bits(&straight);
    let steps = CommitStep::ALL.len();
    let total = cfg.epochs * steps;
    // Every step kind at least once, in a seeded random order of saves.
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let mut points: Vec<usize> = (0..steps)
        .map(|k| rng.random_range(0..cfg.epochs) * steps + k)
        .collect();
    points.push(rng.random_range(0..total));
    for crash in points {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("m");
        let mut model = PartModel::new("torus", &cfg, &dev).unwrap();
        let mut count = 0;
        let err = train_with_faults(&mut model, &ds, Some(&dir), &mut |_| true, &mut |_| {
            count += 1;
            if count > crash {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap_err();
        assert!(err.to_string().contains("interrupted"), "{err}");
        // Saves before the crashed one committed; the crashed one did if its manifest did.
        let (save, step) = (crash / steps, CommitStep::ALL[crash % steps]);
        let committed =
            save + usize::from(matches!(step, CommitStep::Manifest | CommitStep::Cleanup));
        let opened = open_for_training(&dir, "torus", &cfg, false, &dev).unwrap();
        let expected = match committed {
            0 => Start::Fresh,
            n if n == cfg.epochs => Start::Finished,
            n => Start::Resume { epoch: n },
        };
        assert_eq!(
            opened.start, expected,
            "crash after save {save} step {step:?}"
        );
        let mut resumed = opened.model;
        train(&mut resumed, &ds, Some(&dir), &mut |_| true).unwrap();
        assert_eq!(
            model_bits(&resumed),
            truth,
            "crash after save {save} step {step:?}"
        );
        assert_eq!(
            model_bits(&grasp_transfer::load_model(&dir, &dev).unwrap()),
            truth
        );
        // After a save that ran to its end, only the committed generation remains.
        if expected != Start::Finished {
            let names: Vec<String> = snapshot(&dir).into_iter().map(|(n, _)| n).collect();
            assert_eq!(names.len(), 3, "{names:?}");
        }
    }
}

#[test]
fn fuzz_findings_of_the_older_loader_are_refused() {
    // Issue 18: edited sizes in an older `model.json` asked for 32–64 GiB or built a
    // 65536-layer model before the weights were checked. The loader now bounds the sizes and
    // checks the tensor shapes first: each input must be refused with an error naming the
    // folder (an allocation of that size would abort this test process instead).
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("test_data/fuzz");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("bin") {
            continue;
        }
        let data = std::fs::read(&path).unwrap();
        let n = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
        let (json, weights) = data[4..].split_at(n.min(data.len() - 4));
        let model = tempfile::tempdir().unwrap();
        std::fs::write(model.path().join("model.json"), json).unwrap();
        std::fs::write(model.path().join("model.safetensors"), weights).unwrap();
        let err = grasp_transfer::load_model(model.path(), &candle_core::Device::Cpu)
            .err()
            .unwrap_or_else(|| panic!("`{}` was accepted", path.display()));
        assert!(
            err.to_string()
                .contains(&model.path().display().to_string()),
            "`{}`: {err}",
            path.display()
        );
        seen += 1;
    }
    assert_eq!(seen, 7, "the seven findings of docs/reliability.md");
}
