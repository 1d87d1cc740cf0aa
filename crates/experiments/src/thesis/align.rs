//! Coarse-to-fine pose alignment (thesis Fig. 2.3, §2.4; BARF, Lin et al. 2021).
//!
//! N copies of one procedurally drawn glyph ("6", stroke width varying a little per copy), each
//! under a random SE(2) perturbation, are fitted by an auto-decoded image field: copy i has a code
//! z_i (an `nf_core::EmbeddingTable`) that an `nf_core::HyperNetwork` turns into the weights of
//! an `nf_core::Field`, and a learned pose (θ̂_i, t̂_i) mapping its pixels p to the shared
//! canonical frame, q = R(θ̂_i)·p + t̂_i. Everything starts at identity poses and is trained
//! jointly on the reconstruction loss alone (no alignment loss), three ways: no encoding,
//! the full high-frequency encoding from the start, and the coarse-to-fine mask
//! (`nf_core::WindowSchedule`).
//!
//! Pose error is gauge-free: the learned canonical frame may differ from the drawing's by one
//! global transform G, which is fitted (circular mean of the rotation, then least-squares
//! translation) before the per-copy errors are measured; a pairwise relative-pose error, which
//! needs no G at all, is reported too.

use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use nf_core::{
    Adam, EmbeddingInit, FieldConfig, HyperNetworkConfig, ParamGroup, Schedule, WindowSchedule,
    embedding_table, field, hypernetwork, l2_regulariser, seeded_var_builder,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::image::{Image, glyph_copy, psnr};

/// Settings of the alignment figure.
#[derive(Clone, Debug, Serialize)]
pub struct AlignConfig {
    /// Number of perturbed copies.
    pub n_copies: usize,
    /// Image side in pixels.
    pub size: usize,
    /// Hidden widths of the generated field.
    pub hidden: Vec<usize>,
    /// Frequency bands L of the encoded variants.
    pub n_bands: usize,
    /// Code width.
    pub latent_dim: usize,
    /// Hidden widths of each hypernetwork head.
    pub hyper_hidden: Vec<usize>,
    /// Adam steps.
    pub steps: usize,
    /// Random pixels per copy per step.
    pub pixels_per_copy: usize,
    /// Learning rate of the hypernetwork.
    pub lr_net: f64,
    /// Learning rate of the codes.
    pub lr_codes: f64,
    /// Learning rate of the poses.
    pub lr_pose: f64,
    /// Weight of the code regulariser mean(z²).
    pub code_reg: f64,
    /// Rotations drawn from U(−max, max), degrees.
    pub max_rotation_deg: f64,
    /// Translations drawn from U(−max, max)² in normalised units (the image spans [−1, 1]).
    pub max_translation: f64,
    /// Stroke half-widths drawn from this range (normalised units).
    pub half_width: (f64, f64),
    /// Coarse-to-fine window (fractions of `steps`): α rises from 0 to L between them.
    pub c2f_window: (f64, f64),
}

/// One training variant.
#[derive(Clone, Debug, Serialize)]
pub struct AlignVariant {
    /// Label.
    pub name: String,
    /// Bands L of its encoding.
    pub n_bands: usize,
    /// Its schedule of α.
    pub schedule: Schedule,
    /// Mean per-copy rotation error after fitting the global gauge, degrees.
    pub rotation_error_deg: f64,
    /// Mean per-copy translation error after fitting the global gauge, pixels.
    pub translation_error_px: f64,
    /// Rotation error of each copy after fitting the global gauge, degrees.
    pub per_copy_rotation_error_deg: Vec<f64>,
    /// Mean pairwise relative rotation error (gauge-free), degrees.
    pub pairwise_rotation_error_deg: f64,
    /// Mean pairwise relative translation error (gauge-free), pixels.
    pub pairwise_translation_error_px: f64,
    /// PSNR (dB) of all copies rendered with their learned poses and codes.
    pub reconstruction_psnr_db: f64,
    /// Mean squared reconstruction error over all pixels of all copies.
    pub reconstruction_mse: f64,
    /// Training loss (MSE part) at evenly spaced steps.
    pub loss_curve: Vec<(usize, f64)>,
    /// Wall-clock training time.
    pub seconds: f64,
}

/// The data set and the errors of the untrained (identity) poses, for reference.
#[derive(Clone, Debug, Serialize)]
pub struct AlignBaseline {
    /// The drawn perturbations: (θ degrees, tx, ty, stroke half-width) per copy.
    pub perturbations: Vec<[f64; 4]>,
    /// Per-copy rotation error of identity poses after the gauge fit, degrees.
    pub rotation_error_deg: f64,
    /// Per-copy translation error of identity poses after the gauge fit, pixels.
    pub translation_error_px: f64,
}

/// Images for the figure: targets, then per variant (reconstructions, canonical renders).
pub struct AlignImages {
    /// The observed copies.
    pub targets: Vec<Image>,
    /// Per variant: copies rendered with learned poses and codes.
    pub reconstructions: Vec<Vec<Image>>,
    /// Per variant: each code rendered in the drawing's frame (through the fitted gauge).
    pub canonical: Vec<Vec<Image>>,
}

/// An SE(2) transform q = R(θ)·p + t.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Se2 {
    theta: f64,
    t: [f64; 2],
}

impl Se2 {
    fn apply_vec(&self, v: [f64; 2]) -> [f64; 2] {
        let (c, s) = (self.theta.cos(), self.theta.sin());
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }
    fn compose(&self, other: &Se2) -> Se2 {
        let r = self.apply_vec(other.t);
        Se2 {
            theta: self.theta + other.theta,
            t: [r[0] + self.t[0], r[1] + self.t[1]],
        }
    }
    fn inverse(&self) -> Se2 {
        let inv = Se2 {
            theta: -self.theta,
            t: [0.0, 0.0],
        };
        let r = inv.apply_vec(self.t);
        Se2 {
            theta: -self.theta,
            t: [-r[0], -r[1]],
        }
    }
}

fn wrap(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI
}

/// The global G with learned_i ≈ G ∘ truth_i: circular-mean rotation, least-squares translation.
fn fit_gauge(truth: &[Se2], learned: &[Se2]) -> Se2 {
    let (mut sx, mut sy) = (0.0, 0.0);
    for (t, l) in truth.iter().zip(learned) {
        let d = l.theta - t.theta;
        sx += d.cos();
        sy += d.sin();
    }
    let theta = sy.atan2(sx);
    let rot = Se2 {
        theta,
        t: [0.0, 0.0],
    };
    let n = truth.len() as f64;
    let mut t = [0.0, 0.0];
    for (tr, l) in truth.iter().zip(learned) {
        let r = rot.apply_vec(tr.t);
        t[0] += (l.t[0] - r[0]) / n;
        t[1] += (l.t[1] - r[1]) / n;
    }
    Se2 { theta, t }
}

/// Per-copy (rotation error rad, translation error units) after the gauge fit.
fn per_copy_errors(truth: &[Se2], learned: &[Se2]) -> Vec<(f64, f64)> {
    let g = fit_gauge(truth, learned);
    truth
        .iter()
        .zip(learned)
        .map(|(tr, l)| {
            let e = g.compose(tr).inverse().compose(l);
            (wrap(e.theta).abs(), e.t[0].hypot(e.t[1]))
        })
        .collect()
}

/// (mean rotation error rad, mean translation error units) per copy after the gauge fit.
fn gauge_errors(truth: &[Se2], learned: &[Se2]) -> (f64, f64) {
    let errs = per_copy_errors(truth, learned);
    let n = errs.len().max(1) as f64;
    errs.iter()
        .fold((0.0, 0.0), |(r, t), (er, et)| (r + er / n, t + et / n))
}

/// (mean rotation error rad, mean translation error units) of relative poses over all pairs.
fn pairwise_errors(truth: &[Se2], learned: &[Se2]) -> (f64, f64) {
    let (mut r, mut t, mut n) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..truth.len() {
        for j in i + 1..truth.len() {
            let rel_true = truth[i].inverse().compose(&truth[j]);
            let rel_learned = learned[i].inverse().compose(&learned[j]);
            let e = rel_true.inverse().compose(&rel_learned);
            r += wrap(e.theta).abs();
            t += e.t[0].hypot(e.t[1]);
            n += 1.0;
        }
    }
    (r / n.max(1.0), t / n.max(1.0))
}

/// q = R(θ)·p + t for per-copy poses. `p`: `(N, P, 2)`, `theta`: `(N, 1)`, `trans`: `(N, 2)` →
/// `(N, P, 2)`.
fn transform(p: &Tensor, theta: &Tensor, trans: &Tensor) -> candle_core::Result<Tensor> {
    let (n, _, d) = p.dims3()?;
    if d != 2 || theta.dims() != [n, 1] || trans.dims() != [n, 2] {
        candle_core::bail!(
            "transform: points {:?}, theta {:?}, trans {:?}",
            p.shape(),
            theta.shape(),
            trans.shape()
        );
    }
    let th = theta.unsqueeze(2)?; // (N, 1, 1)
    let (c, s) = (th.cos()?, th.sin()?);
    let px = p.narrow(2, 0, 1)?;
    let py = p.narrow(2, 1, 1)?;
    let tx = trans.narrow(1, 0, 1)?.unsqueeze(2)?;
    let ty = trans.narrow(1, 1, 1)?.unsqueeze(2)?;
    let qx = ((px.broadcast_mul(&c)? - py.broadcast_mul(&s)?)?.broadcast_add(&tx))?;
    let qy = ((px.broadcast_mul(&s)? + py.broadcast_mul(&c)?)?.broadcast_add(&ty))?;
    Tensor::cat(&[qx, qy], 2)
}

/// Mean squared error of the reconstruction `rec`, each value clamped to [0, 1], against `targets`.
fn clamped_mse(rec: &[f32], targets: &[f32]) -> f64 {
    rec.iter()
        .zip(targets)
        .map(|(&a, &b)| f64::from(a.clamp(0.0, 1.0) - b).powi(2))
        .sum::<f64>()
        / rec.len() as f64
}

/// The pose `g` repeated for `n` copies, as the rotation (n × 1) and translation (n × 2)
/// tensors `transform` takes.
fn pose_tensors(g: &Se2, n: usize, dev: &Device) -> crate::Result<(Tensor, Tensor)> {
    let g_theta = Tensor::from_vec(vec![g.theta as f32; n], (n, 1), dev)?;
    let g_t = Tensor::from_vec(
        (0..n)
            .flat_map(|_| [g.t[0] as f32, g.t[1] as f32])
            .collect::<Vec<f32>>(),
        (n, 2),
        dev,
    )?;
    Ok((g_theta, g_t))
}

/// The perturbed copies of the experiment: their `canonical_from_copy` poses, their images,
/// and the baseline of identity poses.
fn perturbed_copies(cfg: &AlignConfig, seed: u64) -> (Vec<Se2>, Vec<Image>, AlignBaseline) {
    let (n, s) = (cfg.n_copies, cfg.size);
    let px_per_unit = (s - 1) as f64 / 2.0;
    // The data: canonical_from_copy poses and stroke widths.
    let mut data_rng = ChaCha8Rng::seed_from_u64(seed);
    let max_rot = cfg.max_rotation_deg.to_radians();
    let mut truth = Vec::with_capacity(n);
    let mut perturbations = Vec::with_capacity(n);
    let mut targets = Vec::with_capacity(n);
    for _ in 0..n {
        let theta = data_rng.random_range(-max_rot..=max_rot);
        let t = [
            data_rng.random_range(-cfg.max_translation..=cfg.max_translation),
            data_rng.random_range(-cfg.max_translation..=cfg.max_translation),
        ];
        let hw = data_rng.random_range(cfg.half_width.0..=cfg.half_width.1);
        truth.push(Se2 { theta, t });
        perturbations.push([theta.to_degrees(), t[0], t[1], hw]);
        targets.push(glyph_copy(s, theta, t, hw));
    }
    let identity = vec![
        Se2 {
            theta: 0.0,
            t: [0.0, 0.0]
        };
        n
    ];
    let (r0, t0) = gauge_errors(&truth, &identity);
    let baseline = AlignBaseline {
        perturbations,
        rotation_error_deg: r0.to_degrees(),
        translation_error_px: t0 * px_per_unit,
    };
    (truth, targets, baseline)
}

/// The three variants compared: name, frequency bands, schedule.
fn variants(cfg: &AlignConfig) -> [(&'static str, usize, Schedule); 3] {
    [
        ("no encoding", 0, Schedule::AllBands),
        ("high frequency", cfg.n_bands, Schedule::AllBands),
        (
            "coarse-to-fine",
            cfg.n_bands,
            Schedule::Window(WindowSchedule {
                total_epochs: cfg.steps as f64,
                start: cfg.c2f_window.0,
                end: cfg.c2f_window.1,
            }),
        ),
    ]
}

/// The `size`×`size` one-channel images whose pixels `v` holds one after the other.
fn images_of(v: &[f32], size: usize) -> Vec<Image> {
    v.chunks(size * size)
        .map(|c| Image {
            width: size,
            height: size,
            channels: 1,
            data: c.to_vec(),
        })
        .collect()
}

/// The poses the model learned, from its rotation `theta` (n × 1) and translation `trans` (n × 2).
fn learned_poses(theta: &Var, trans: &Var) -> crate::Result<Vec<Se2>> {
    let th: Vec<f32> = theta.as_tensor().flatten_all()?.to_vec1()?;
    let tr: Vec<f32> = trans.as_tensor().flatten_all()?.to_vec1()?;
    Ok((0..th.len())
        .map(|i| Se2 {
            theta: f64::from(th[i]),
            t: [f64::from(tr[2 * i]), f64::from(tr[2 * i + 1])],
        })
        .collect())
}

/// Draws the data, trains the three variants and measures them.
pub fn run(
    cfg: &AlignConfig,
    seed: u64,
    progress: crate::Progress,
) -> crate::Result<(AlignBaseline, Vec<AlignVariant>, AlignImages)> {
    let dev = Device::Cpu;
    let (n, s) = (cfg.n_copies, cfg.size);
    let npx = s * s;
    let px_per_unit = (s - 1) as f64 / 2.0;

    let (truth, targets, baseline) = perturbed_copies(cfg, seed);

    let coords: Vec<[f32; 2]> = Image::pixel_coords(s);
    let all_targets: Vec<f32> = targets
        .iter()
        .flat_map(|t| t.data.iter().copied())
        .collect();
    let full_p = Tensor::from_vec(
        (0..n)
            .flat_map(|_| coords.iter().flatten().copied())
            .collect::<Vec<f32>>(),
        (n, npx, 2),
        &dev,
    )?;

    let variants = variants(cfg);
    let mut results = Vec::new();
    let mut images = AlignImages {
        targets: targets.clone(),
        reconstructions: Vec::new(),
        canonical: Vec::new(),
    };
    for (k, (name, n_bands, schedule)) in variants.into_iter().enumerate() {
        let start = Instant::now();
        let mut init_rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1000 + k as u64));
        // The same pixel batches for every variant.
        let mut batch_rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(2000));
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, &mut init_rng, DType::F32, &dev);
        let fcfg = FieldConfig {
            in_dim: 2,
            out_dim: 1,
            hidden: cfg.hidden.clone(),
            n_bands,
            lipschitz: false,
        };
        let f = field(&fcfg, vb.pp("field"))?;
        let hcfg = HyperNetworkConfig {
            latent_dim: cfg.latent_dim,
            hidden: cfg.hyper_hidden.clone(),
        };
        let hyper = hypernetwork(&hcfg, &fcfg.layer_dims(), vb.pp("hyper"))?;
        let codes = embedding_table(
            n,
            cfg.latent_dim,
            EmbeddingInit::Normal { std: 0.01 },
            vb.pp("codes"),
        )?;
        let theta = Var::zeros((n, 1), DType::F32, &dev)?;
        let trans = Var::zeros((n, 2), DType::F32, &dev)?;
        let mut opt = Adam::new(vec![
            ParamGroup::new(hyper.vars()?, cfg.lr_net),
            ParamGroup::new(vec![codes.var()?], cfg.lr_codes),
            ParamGroup::new(vec![theta.clone(), trans.clone()], cfg.lr_pose),
        ])?;
        let every = (cfg.steps / 10).max(1);
        let mut curve = Vec::new();
        for step in 0..cfg.steps {
            let alpha = schedule.alpha(step as f64, n_bands);
            let mut p = Vec::with_capacity(n * cfg.pixels_per_copy * 2);
            let mut y = Vec::with_capacity(n * cfg.pixels_per_copy);
            for i in 0..n {
                for _ in 0..cfg.pixels_per_copy {
                    let j = batch_rng.random_range(0..npx);
                    p.extend_from_slice(&coords[j]);
                    y.push(all_targets[i * npx + j]);
                }
            }
            let p = Tensor::from_vec(p, (n, cfg.pixels_per_copy, 2), &dev)?;
            let y = Tensor::from_vec(y, (n, cfg.pixels_per_copy, 1), &dev)?;
            let q = transform(&p, theta.as_tensor(), trans.as_tensor())?;
            let params = hyper.forward(codes.table())?;
            let pred = f.forward_generated(&params, &q, alpha)?;
            let mse = (pred - &y)?.sqr()?.mean_all()?;
            let loss = (&mse + (l2_regulariser(codes.table())? * cfg.code_reg)?)?;
            if step % every == 0 {
                let v = f64::from(mse.to_scalar::<f32>()?);
                if !v.is_finite() {
                    return Err(crate::Error::Diverged {
                        name: name.to_string(),
                        step,
                        loss: v,
                    });
                }
                curve.push((step, v));
            }
            opt.backward_step(&loss)?;
        }

        // Measurements, with the schedule at its end (all bands open for the encoded variants).
        let alpha = schedule.alpha(cfg.steps as f64, n_bands);
        let params = hyper.forward(codes.table())?;
        let q = transform(&full_p, theta.as_tensor(), trans.as_tensor())?;
        let rec: Vec<f32> = f
            .forward_generated(&params, &q, alpha)?
            .flatten_all()?
            .to_vec1()?;
        let mse = clamped_mse(&rec, &all_targets);
        curve.push((cfg.steps, mse));
        let learned = learned_poses(&theta, &trans)?;
        let (rot, tra) = gauge_errors(&truth, &learned);
        let per_copy: Vec<f64> = per_copy_errors(&truth, &learned)
            .iter()
            .map(|e| e.0.to_degrees())
            .collect();
        let (prot, ptra) = pairwise_errors(&truth, &learned);

        // Canonical renders: every code seen through the fitted gauge, i.e. in the drawing's frame.
        let g = fit_gauge(&truth, &learned);
        let (g_theta, g_t) = pose_tensors(&g, n, &dev)?;
        let qc = transform(&full_p, &g_theta, &g_t)?;
        let canon: Vec<f32> = f
            .forward_generated(&params, &qc, alpha)?
            .flatten_all()?
            .to_vec1()?;
        images.reconstructions.push(images_of(&rec, s));
        images.canonical.push(images_of(&canon, s));
        let variant = AlignVariant {
            name: name.to_string(),
            n_bands,
            schedule,
            rotation_error_deg: rot.to_degrees(),
            translation_error_px: tra * px_per_unit,
            per_copy_rotation_error_deg: per_copy,
            pairwise_rotation_error_deg: prot.to_degrees(),
            pairwise_translation_error_px: ptra * px_per_unit,
            reconstruction_psnr_db: psnr(&rec, &all_targets),
            reconstruction_mse: mse,
            loss_curve: curve,
            seconds: start.elapsed().as_secs_f64(),
        };
        progress(&format!(
            "alignment: {name}: rotation error {:.2} deg, translation {:.2} px, reconstruction {:.2} dB ({:.1} s)",
            variant.rotation_error_deg,
            variant.translation_error_px,
            variant.reconstruction_psnr_db,
            variant.seconds
        ));
        results.push(variant);
    }
    Ok((baseline, results, images))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn se2(theta: f64, x: f64, y: f64) -> Se2 {
        Se2 { theta, t: [x, y] }
    }

    #[test]
    fn se2_group_laws() {
        let a = se2(0.7, 0.2, -0.1);
        let b = se2(-1.9, -0.4, 0.3);
        let p = [0.35, -0.8];
        // (a ∘ b)(p) = a(b(p)), checked on the explicit formula.
        let apply = |g: &Se2, p: [f64; 2]| {
            let r = g.apply_vec(p);
            [r[0] + g.t[0], r[1] + g.t[1]]
        };
        let ab = a.compose(&b);
        let lhs = apply(&ab, p);
        let rhs = apply(&a, apply(&b, p));
        assert!((lhs[0] - rhs[0]).abs() < 1e-12 && (lhs[1] - rhs[1]).abs() < 1e-12);
        let id = a.compose(&a.inverse());
        assert!(id.theta.abs() < 1e-12 && id.t[0].abs() < 1e-12 && id.t[1].abs() < 1e-12);
    }

    #[test]
    fn errors_ignore_a_global_gauge_and_see_a_wrong_pose() {
        let truth = vec![
            se2(0.3, 0.1, 0.0),
            se2(-0.2, -0.1, 0.2),
            se2(0.05, 0.0, -0.15),
        ];
        let g = se2(1.1, 0.3, -0.2);
        let learned: Vec<Se2> = truth.iter().map(|t| g.compose(t)).collect();
        let (r, t) = gauge_errors(&truth, &learned);
        let (pr, pt) = pairwise_errors(&truth, &learned);
        assert!(
            r < 1e-12 && t < 1e-12 && pr < 1e-12 && pt < 1e-12,
            "{r} {t} {pr} {pt}"
        );
        // Perturb one copy's rotation by 0.3 rad: the pairwise error of its two pairs is 0.3 each,
        // so the mean over the three pairs is 0.2.
        let mut wrong = learned.clone();
        wrong[1].theta += 0.3;
        let (pr, _) = pairwise_errors(&truth, &wrong);
        assert!((pr - 0.2).abs() < 1e-12, "{pr}");
        let (r, _) = gauge_errors(&truth, &wrong);
        assert!(r > 0.1);
    }

    #[test]
    fn transform_matches_se2() {
        let dev = Device::Cpu;
        let p = Tensor::new(&[[[0.5f32, -0.25], [0.1, 0.9]]], &dev).unwrap();
        let theta = Tensor::new(&[[0.6f32]], &dev).unwrap();
        let trans = Tensor::new(&[[0.2f32, -0.3]], &dev).unwrap();
        let q: Vec<Vec<f32>> = transform(&p, &theta, &trans)
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec2()
            .unwrap();
        let g = se2(0.6, 0.2, -0.3);
        for (k, pt) in [[0.5, -0.25], [0.1, 0.9]].iter().enumerate() {
            let r = g.apply_vec(*pt);
            assert!((f64::from(q[k][0]) - (r[0] + 0.2)).abs() < 1e-6);
            assert!((f64::from(q[k][1]) - (r[1] - 0.3)).abs() < 1e-6);
        }
    }
}
