//! Spectral bias (thesis Fig. 2.2, §2.4): one image fitted by the same ReLU coordinate MLP with
//! no positional encoding, a low-frequency and a high-frequency encoding (`nf_core::Field`).

use std::time::Instant;

use crate::error::Context;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use nf_core::{Adam, FieldConfig, ParamGroup, field, seeded_var_builder};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::image::{Image, psnr, test_image};

/// Settings of the spectral-bias figure.
#[derive(Clone, Debug, Serialize)]
pub struct SpectralConfig {
    /// Image side in pixels.
    pub size: usize,
    /// Hidden widths of the MLP (the same for every variant).
    pub hidden: Vec<usize>,
    /// Full-batch Adam steps.
    pub steps: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// The encodings compared: (label, number of bands L; 0 = raw coordinates).
    pub variants: Vec<(String, usize)>,
}

/// What one variant reached.
#[derive(Clone, Debug, Serialize)]
pub struct SpectralVariant {
    /// Label.
    pub name: String,
    /// Bands L of its encoding.
    pub n_bands: usize,
    /// PSNR (dB) of the final prediction (clamped to [0, 1]) against the image.
    pub psnr_db: f64,
    /// PSNR (dB) of the training loss at evenly spaced steps: (step, dB).
    pub psnr_curve: Vec<(usize, f64)>,
    /// Trainable parameters.
    pub n_params: usize,
    /// Wall-clock training time.
    pub seconds: f64,
}

/// Fits every variant; returns the results and the images (target first, then one per variant).
pub fn run(
    cfg: &SpectralConfig,
    seed: u64,
    progress: crate::Progress,
) -> crate::Result<(Vec<SpectralVariant>, Vec<Image>)> {
    let dev = Device::Cpu;
    let target = test_image(cfg.size);
    let n = cfg.size * cfg.size;
    let coords: Vec<f32> = Image::pixel_coords(cfg.size)
        .into_iter()
        .flatten()
        .collect();
    let x = Tensor::from_vec(coords, (n, 2), &dev)?;
    let y = Tensor::from_vec(target.data.clone(), (n, 3), &dev)?;
    let mut results = Vec::new();
    let mut images = vec![target.clone()];
    for (k, (name, n_bands)) in cfg.variants.iter().enumerate() {
        let start = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(k as u64));
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, &mut rng, DType::F32, &dev);
        let fcfg = FieldConfig {
            in_dim: 2,
            out_dim: 3,
            hidden: cfg.hidden.clone(),
            n_bands: *n_bands,
            lipschitz: false,
        };
        let f = field(&fcfg, vb).with_context(|| format!("building the `{name}` field"))?;
        let vars = f.vars()?;
        let n_params = vars.iter().map(|v| v.elem_count()).sum();
        let mut opt = Adam::new(vec![ParamGroup::new(vars, cfg.lr)])?;
        let alpha = *n_bands as f64; // every band fully on: no coarse-to-fine here
        let every = (cfg.steps / 10).max(1);
        let mut curve = Vec::new();
        for step in 0..cfg.steps {
            let loss = (f.forward(&x, alpha)? - &y)?.sqr()?.mean_all()?;
            if step % every == 0 {
                let mse = f64::from(loss.to_scalar::<f32>()?);
                if !mse.is_finite() {
                    return Err(crate::Error::Diverged {
                        name: name.to_string(),
                        step,
                        loss: mse,
                    });
                }
                curve.push((step, -10.0 * mse.max(1e-12).log10()));
            }
            opt.backward_step(&loss)?;
        }
        let pred: Vec<f32> = f.forward(&x, alpha)?.flatten_all()?.to_vec1()?;
        let db = psnr(&pred, &target.data);
        curve.push((cfg.steps, db));
        results.push(SpectralVariant {
            name: name.clone(),
            n_bands: *n_bands,
            psnr_db: db,
            psnr_curve: curve,
            n_params,
            seconds: start.elapsed().as_secs_f64(),
        });
        images.push(Image {
            width: cfg.size,
            height: cfg.size,
            channels: 3,
            data: pred,
        });
        progress(&format!("spectral bias: {name} (L = {n_bands}) {db:.2} dB"));
    }
    Ok((results, images))
}
