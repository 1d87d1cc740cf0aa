//! Conditional Neural Movement Primitives (Seker et al. 2019) as in the official baseline code (spec §5.3):
//! encoder MLP(c + 1 + dof → 128 → 128 → 128, ReLU) per observation (t, q) with the condition c,
//! mean over observations; decoder MLP(128 + 1 → 128 → 128 → 2·dof) giving a mean and
//! σ = softplus(raw) + 10⁻³; negative log-likelihood of an independent Normal.
//! Training conditions on 1–5 random (t, q) points of each demonstration and predicts every step;
//! testing conditions on the first step (t₀, q₀).
//!
//! The condition c is either the task parameters (min-max scaled to [−1, 1] and rounded to 2 decimals,
//! as the official dataset class does) or a 128-d CNN feature of the scene image, trained jointly
//! (CNN-CNMP): stride-2 Conv(k4, p1, no bias) + LeakyReLU(0.2) layers with 8, 16, 32, … channels until
//! the map is 4 × 4, then Conv(→128, k4, s1, no padding) to 1 × 1 — five stride-2 layers (3→8→…→128) for
//! 128 × 128 input as in the official CNN, four for 64 × 64. Images are scaled to [0, 1] and may be
//! box-downsampled first ([`CnmpConfig::image_size`]) to keep CPU runs short.

use candle_core::{D, DType, Device, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Linear, Module, VarBuilder, VarMap};
use nf_core::{FusedAdam, fused::fused_mlp};
use nf_core::{Layer, MlpParams, ParamGroup};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{param_ranges, scale_params};
use crate::demo::{Demonstration, SceneImage, Trajectory};
use crate::error::{Error, Result};

/// What the CNMP is conditioned on besides the observed (t, q) points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CnmpCondition {
    /// The true task parameters (CNMP).
    TaskParams,
    /// A CNN feature of the scene image (CNN-CNMP).
    Image,
}

/// CNMP training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CnmpConfig {
    /// The condition.
    pub condition: CnmpCondition,
    /// Width of the encoder and decoder layers (128).
    pub hidden: usize,
    /// Adam steps.
    pub iterations: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Demonstrations per step.
    pub batch: usize,
    /// Largest number of observed points per demonstration in training (5).
    pub max_observations: usize,
    /// CNN-CNMP: images are box-downsampled to this square size first (0: as they are).
    pub image_size: usize,
}

impl CnmpConfig {
    /// Defaults for a condition.
    pub fn new(condition: CnmpCondition) -> Self {
        Self {
            condition,
            hidden: 128,
            iterations: 3000,
            lr: 1e-3,
            batch: 8,
            max_observations: 5,
            image_size: 0,
        }
    }
}

fn mlp(dims: &[usize], vb: VarBuilder) -> Result<Vec<Linear>> {
    Ok(dims
        .windows(2)
        .enumerate()
        .map(|(k, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("l{k}"))))
        .collect::<candle_core::Result<Vec<_>>>()?)
}

/// `x` `(B, N, in)` → `(B, N, out)`: the ReLU MLP (no activation after the last layer) as one
/// `(B·N, in)` matrix through nf-core's fused MLP kernel (forward and backward in one op);
/// the candle `Linear` weights `(out, in)` are passed transposed, so their gradients are the
/// usual ones.
fn run(layers: &[Linear], x: &Tensor) -> Result<Tensor> {
    let (b, n, i) = x.dims3()?;
    let params = MlpParams {
        layers: layers
            .iter()
            .enumerate()
            .map(|(layer, l)| {
                let bias = l.bias().cloned().ok_or(Error::MissingBias { layer })?;
                Ok(Layer {
                    weight: l.weight().t()?,
                    bias,
                })
            })
            .collect::<Result<Vec<_>>>()?,
    };
    let h = fused_mlp(&params, &x.reshape((b * n, i))?)?;
    let o = h.dim(1)?;
    Ok(h.reshape((b, n, o))?)
}

/// A trained CNMP or CNN-CNMP.
pub struct Cnmp {
    config: CnmpCondition,
    device: Device,
    dof: usize,
    ranges: Vec<(f64, f64)>,
    native_size: usize,
    image_size: usize,
    encoder: Vec<Linear>,
    decoder: Vec<Linear>,
    cnn: Vec<Conv2d>,
    /// Kept so the variables outlive training.
    _varmap: VarMap,
}

impl std::fmt::Debug for Cnmp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cnmp")
            .field("condition", &self.config)
            .field("dof", &self.dof)
            .finish()
    }
}

/// `(B, 3, size, size)` in [0, 1]; each output pixel averages a `f × f` block of the `size·f` input.
fn image_tensor(imgs: &[&SceneImage], native: usize, size: usize, dev: &Device) -> Result<Tensor> {
    let f = native / size;
    let mut v = Vec::with_capacity(imgs.len() * 3 * size * size);
    for img in imgs {
        img.check_size(native, native, std::path::Path::new("cnn-cnmp scene"))?;
        for c in 0..3 {
            for r in 0..size {
                for col in 0..size {
                    let mut acc = 0.0f32;
                    for dr in 0..f {
                        for dc in 0..f {
                            acc += img.pixel(r * f + dr, col * f + dc)[c] as f32;
                        }
                    }
                    v.push(acc / (255.0 * (f * f) as f32));
                }
            }
        }
    }
    Ok(Tensor::from_vec(v, (imgs.len(), 3, size, size), dev)?)
}

fn centred_t(tr: &Trajectory) -> Vec<f32> {
    crate::data::centred_times(tr)
}

impl Cnmp {
    /// Condition vectors `(B, c)` of the given demonstrations (task parameters or CNN features).
    fn condition(&self, demos: &[&Demonstration]) -> Result<Tensor> {
        match self.config {
            CnmpCondition::TaskParams => {
                let mut v = Vec::new();
                for d in demos {
                    let p = d.task_params.as_deref().ok_or_else(|| Error::Demo {
                        path: d.name.clone().into(),
                        message: "no task parameters for the cnmp baseline".into(),
                    })?;
                    v.extend(
                        scale_params(p, &self.ranges)?
                            .into_iter()
                            .map(|x| ((x * 100.0).round() / 100.0) as f32),
                    );
                }
                Ok(Tensor::from_vec(
                    v,
                    (demos.len(), self.ranges.len()),
                    &self.device,
                )?)
            }
            CnmpCondition::Image => {
                let imgs: Vec<&SceneImage> = demos.iter().map(|d| &d.scene).collect();
                let mut h = image_tensor(&imgs, self.native_size, self.image_size, &self.device)?;
                let n = self.cnn.len();
                for (k, c) in self.cnn.iter().enumerate() {
                    h = c.forward(&h)?;
                    if k + 1 < n {
                        h = candle_nn::ops::leaky_relu(&h, 0.2)?;
                    }
                }
                Ok(h.flatten_from(1)?)
            }
        }
    }

    /// Mean and σ `(B, T, dof)` at centred times `t` `(B, T, 1)` given observations `(B, O, 1 + dof)`.
    fn forward(&self, cond: &Tensor, obs: &Tensor, t: &Tensor) -> Result<(Tensor, Tensor)> {
        let (b, o, _) = obs.dims3()?;
        let (_, tn, _) = t.dims3()?;
        let c = cond.unsqueeze(1)?.broadcast_as((b, o, cond.dim(1)?))?;
        let x = Tensor::cat(&[&c, obs], D::Minus1)?;
        let r = run(&self.encoder, &x)?.mean(1)?; // (B, hidden)
        let h = r.dim(1)?;
        let rr = r.unsqueeze(1)?.broadcast_as((b, tn, h))?;
        let out = run(&self.decoder, &Tensor::cat(&[&rr, t], D::Minus1)?)?;
        let mean = out.narrow(2, 0, self.dof)?;
        let sigma = (nf_core::softplus(&out.narrow(2, self.dof, self.dof)?)? + 1e-3)?;
        Ok((mean, sigma))
    }

    /// The predicted mean trajectory of `test` at its own time stamps, conditioned on its first step
    /// and on its task parameters or scene image.
    pub fn predict(&self, test: &Demonstration) -> Result<Trajectory> {
        let tr = &test.trajectory;
        if tr.dof() != self.dof {
            return Err(Error::Demo {
                path: test.name.clone().into(),
                message: format!("{} joints; the cnmp was trained on {}", tr.dof(), self.dof),
            });
        }
        let cond = self.condition(&[test])?;
        let ts = centred_t(tr);
        let mut o = vec![ts[0]];
        o.extend(tr.row(0).iter().map(|&v| v as f32));
        let obs = Tensor::from_vec(o, (1, 1, 1 + self.dof), &self.device)?;
        let t = Tensor::from_vec(ts, (1, tr.steps(), 1), &self.device)?;
        let (mean, _) = self.forward(&cond, &obs, &t)?;
        let q: Vec<f64> = mean.flatten_all()?.to_dtype(DType::F64)?.to_vec1()?;
        Trajectory::new(tr.t().to_vec(), q, self.dof)?.with_joint_names(tr.joint_names().to_vec())
    }
}

/// Trains a CNMP (task parameters) or CNN-CNMP (image) on `demos`.
pub fn train_cnmp(
    demos: &[Demonstration],
    cfg: &CnmpConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Cnmp> {
    crate::demo::check_consistent(demos, std::path::Path::new("<training set>"))?;
    if cfg.iterations == 0 || cfg.batch == 0 || cfg.max_observations == 0 || cfg.hidden == 0 {
        return Err(Error::ZeroSized {
            what: "cnmp",
            settings: format!("{cfg:?}"),
        });
    }
    let dof = demos[0].trajectory.dof();
    let steps = demos[0].trajectory.steps();
    let varmap = VarMap::new();
    let vb = nf_core::seeded_var_builder(&varmap, rng, DType::F32, device);
    let native = demos[0].scene.width;
    let (ranges, cond_dim, cnn, image_size) = match cfg.condition {
        CnmpCondition::TaskParams => {
            let r = param_ranges(demos)?;
            let m = r.len();
            (r, m, Vec::new(), 0)
        }
        CnmpCondition::Image => {
            let s = if cfg.image_size == 0 {
                native
            } else {
                cfg.image_size
            };
            if demos[0].scene.height != native
                || !s.is_power_of_two()
                || s < 8
                || !native.is_multiple_of(s)
            {
                return Err(Error::CnnImageSize {
                    width: native,
                    height: demos[0].scene.height,
                    size: s,
                });
            }
            let n_stride = s.trailing_zeros() as usize - 2;
            let conv = |stride, padding| Conv2dConfig {
                padding,
                stride,
                dilation: 1,
                groups: 1,
                cudnn_fwd_algo: None,
            };
            let mut layers = Vec::new();
            let mut ch = 3;
            for k in 0..n_stride {
                let out = 8 << k;
                layers.push(candle_nn::conv2d_no_bias(
                    ch,
                    out,
                    4,
                    conv(2, 1),
                    vb.pp(format!("cnn.{k}")),
                )?);
                ch = out;
            }
            layers.push(candle_nn::conv2d_no_bias(
                ch,
                128,
                4,
                conv(1, 0),
                vb.pp("cnn.last"),
            )?);
            (Vec::new(), 128, layers, s)
        }
    };
    let h = cfg.hidden;
    let encoder = mlp(&[cond_dim + 1 + dof, h, h, h], vb.pp("encoder"))?;
    let decoder = mlp(&[h + 1, h, h, 2 * dof], vb.pp("decoder"))?;
    let model = Cnmp {
        config: cfg.condition,
        device: device.clone(),
        dof,
        ranges,
        native_size: native,
        image_size,
        encoder,
        decoder,
        cnn,
        _varmap: varmap.clone(),
    };
    // torch Adam (β = (0.9, 0.999), ε = 1e-8, no weight decay).
    let mut opt = FusedAdam::new(vec![ParamGroup::new(varmap.all_vars(), cfg.lr)])?;
    let times: Vec<Vec<f32>> = demos.iter().map(|d| centred_t(&d.trajectory)).collect();
    let batch = cfg.batch.min(demos.len());
    for it in 0..cfg.iterations {
        let idx: Vec<usize> = (0..batch)
            .map(|_| rng.random_range(0..demos.len()))
            .collect();
        let n_obs = rng.random_range(1..=cfg.max_observations);
        let mut o = Vec::with_capacity(batch * n_obs * (1 + dof));
        let mut t = Vec::with_capacity(batch * steps);
        let mut y = Vec::with_capacity(batch * steps * dof);
        for &i in &idx {
            let tr = &demos[i].trajectory;
            for _ in 0..n_obs {
                let s = rng.random_range(0..steps);
                o.push(times[i][s]);
                o.extend(tr.row(s).iter().map(|&v| v as f32));
            }
            t.extend_from_slice(&times[i]);
            y.extend(tr.q().iter().map(|&v| v as f32));
        }
        let obs = Tensor::from_vec(o, (batch, n_obs, 1 + dof), device)?;
        let tt = Tensor::from_vec(t, (batch, steps, 1), device)?;
        let yy = Tensor::from_vec(y, (batch, steps, dof), device)?;
        let sel: Vec<&Demonstration> = idx.iter().map(|&i| &demos[i]).collect();
        let cond = model.condition(&sel)?;
        let (mean, sigma) = model.forward(&cond, &obs, &tt)?;
        // NLL of N(mean, σ²) up to the constant ½·log 2π.
        let nll = (sigma.log()? + ((yy - mean)? / &sigma)?.sqr()? * 0.5)?.mean_all()?;
        let v = nll.to_scalar::<f32>()?;
        crate::error::finite(v as f64, "cnmp", "iteration", it)?;
        opt.backward_step(&nll)?;
    }
    Ok(model)
}
