//! ReLU MLPs over explicit parameter structs: own weights `(in, out)` shared by all points,
//! or generated per-instance weights `(B, in, out)` (the hypernetwork's output).
//!
//! Every layer computes y = x·W + b; ReLU after every layer but the last (linear output).
//! The forward functions take an [`MlpParams`] so that a fused kernel can later replace
//! [`mlp_forward`] / [`batched_mlp`] without touching callers.
//!
//! Forward-mode input gradients (no double backprop): with J = ∂h/∂x of shape
//! `(..., d, in)`, each layer maps J ← (J·W) ⊙ σ′(z), σ′(z) = [z > 0] for hidden layers
//! and 1 for the output layer.
//!
//! Weight layout: this crate stores `(in, out)`; PyTorch `nn.Linear` and the official
//! hypernetworks store `(out, in)` and compute x·Wᵀ (transpose when mapping checkpoints).

use candle_core::{D, Result, Tensor};
use candle_nn::{Init, VarBuilder};

/// One affine layer: `weight` `(in, out)` with `bias` `(out)`, or generated `weight`
/// `(B, in, out)` with `bias` `(B, out)`.
#[derive(Debug, Clone)]
pub struct Layer {
    /// `(in, out)` or `(B, in, out)`.
    pub weight: Tensor,
    /// `(out)` or `(B, out)`.
    pub bias: Tensor,
}

/// The parameters of one MLP: its layers in order.
#[derive(Debug, Clone)]
pub struct MlpParams {
    /// Layers, input first.
    pub layers: Vec<Layer>,
}

impl MlpParams {
    /// `Some(B)` for generated (batched) parameters, `None` for shared ones; errors on a mix
    /// or on inconsistent shapes.
    pub fn batch(&self) -> Result<Option<usize>> {
        let mut batch = None;
        let mut prev_out: Option<usize> = None;
        for (k, l) in self.layers.iter().enumerate() {
            let (b, i, o, bias_ok) = match l.weight.rank() {
                2 => {
                    let (i, o) = l.weight.dims2()?;
                    (None, i, o, l.bias.dims() == [o])
                }
                3 => {
                    let (b, i, o) = l.weight.dims3()?;
                    (Some(b), i, o, l.bias.dims() == [b, o])
                }
                _ => candle_core::bail!("layer {k}: weight shape {:?}", l.weight.shape()),
            };
            if !bias_ok {
                candle_core::bail!(
                    "layer {k}: bias shape {:?} does not match weight {:?}",
                    l.bias.shape(),
                    l.weight.shape()
                );
            }
            if k == 0 {
                batch = b;
            } else if b != batch {
                candle_core::bail!("layer {k}: batch {b:?} differs from layer 0's {batch:?}");
            }
            if let Some(p) = prev_out
                && p != i
            {
                candle_core::bail!("layer {k}: input width {i} after output width {p}");
            }
            prev_out = Some(o);
        }
        Ok(batch)
    }

    /// `(in, out)` of every layer.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        self.layers
            .iter()
            .map(|l| {
                let d = l.weight.dims();
                (d[d.len() - 2], d[d.len() - 1])
            })
            .collect()
    }

    /// All weight and bias tensors, layer by layer (weight, bias, weight, bias, …).
    pub fn tensors(&self) -> Vec<Tensor> {
        self.layers
            .iter()
            .flat_map(|l| [l.weight.clone(), l.bias.clone()])
            .collect()
    }
}

/// Own (shared) MLP weights with the official field initialisation (both methods):
/// weights N(0, std = 2/fan_in) (std, not variance), biases U(±1/√fan_in).
///
/// `dims` = `[in, hidden…, out]`; variables `layers.{k}.weight` `(dims[k], dims[k+1])` and
/// `layers.{k}.bias` `(dims[k+1])` under `vb`.
pub fn mlp_params(dims: &[usize], vb: VarBuilder) -> Result<MlpParams> {
    if dims.len() < 2 {
        candle_core::bail!("an mlp needs at least input and output widths, got {dims:?}");
    }
    let layers = dims
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let (i, o) = (w[0], w[1]);
            let vbk = vb.pp(format!("layers.{k}"));
            let weight = vbk.get_with_hints(
                (i, o),
                "weight",
                Init::Randn {
                    mean: 0.0,
                    stdev: 2.0 / i as f64,
                },
            )?;
            let bound = 1.0 / (i as f64).sqrt();
            let bias = vbk.get_with_hints(
                o,
                "bias",
                Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?;
            Ok(Layer { weight, bias })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(MlpParams { layers })
}

fn affine(layer: &Layer, h: &Tensor) -> Result<Tensor> {
    match layer.weight.rank() {
        2 => {
            let (i, o) = layer.weight.dims2()?;
            let dims = h.dims().to_vec();
            if dims.last() != Some(&i) {
                candle_core::bail!("mlp layer expects width {i}, input shape {:?}", h.shape());
            }
            let m = h.elem_count() / i;
            let mut out_shape = dims[..dims.len() - 1].to_vec();
            out_shape.push(o);
            h.reshape((m, i))?
                .matmul(&layer.weight)?
                .broadcast_add(&layer.bias)?
                .reshape(out_shape)
        }
        3 => {
            let (b, i, _) = layer.weight.dims3()?;
            let (bh, _, ih) = h.dims3()?;
            if bh != b || ih != i {
                candle_core::bail!(
                    "generated layer (B={b}, in={i}) applied to points of shape {:?}",
                    h.shape()
                );
            }
            h.matmul(&layer.weight)?
                .broadcast_add(&layer.bias.unsqueeze(1)?)
        }
        _ => candle_core::bail!("mlp weight shape {:?}", layer.weight.shape()),
    }
}

/// Runs the MLP. Shared params: `x` `(..., in)` → `(..., out)`; generated params (batch B):
/// `x` `(B, N, in)` → `(B, N, out)`.
pub fn mlp_forward(params: &MlpParams, x: &Tensor) -> Result<Tensor> {
    params.batch()?;
    let n = params.layers.len();
    let mut h = x.clone();
    for (k, l) in params.layers.iter().enumerate() {
        h = affine(l, &h)?;
        if k + 1 < n {
            h = h.relu()?;
        }
    }
    Ok(h)
}

/// The batched generated-weights MLP: per-instance weights `(B, in, out)`, biases `(B, out)`,
/// points `x` `(B, N, in)` → `(B, N, out)`. Errors on shared parameters.
pub fn batched_mlp(params: &MlpParams, x: &Tensor) -> Result<Tensor> {
    let Some(b) = params.batch()? else {
        candle_core::bail!("batched_mlp needs generated (B, in, out) weights");
    };
    let (bx, _, _) = x.dims3()?;
    if bx != b {
        candle_core::bail!("batched_mlp: {b} weight sets for {bx} point sets");
    }
    mlp_forward(params, x)
}

/// Runs the MLP and propagates a Jacobian forward: `jac` = ∂x/∂u of shape `(..., d, in)`
/// for some d-dimensional u (the identity for u = x); returns (`(..., out)`, ∂y/∂u
/// `(..., d, out)`). Leading dims as in [`mlp_forward`] (`(B, N)` for generated params).
pub fn mlp_forward_with_jacobian(
    params: &MlpParams,
    x: &Tensor,
    jac: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let batch = params.batch()?;
    if jac.rank() != x.rank() + 1 || jac.dims()[..x.rank() - 1] != x.dims()[..x.rank() - 1] {
        candle_core::bail!(
            "jacobian shape {:?} does not match input shape {:?}",
            jac.shape(),
            x.shape()
        );
    }
    let n = params.layers.len();
    let mut h = x.clone();
    let mut j = jac.clone();
    for (k, l) in params.layers.iter().enumerate() {
        let z = affine(l, &h)?;
        // J·W: fold d into the point axis so the same affine layout applies.
        let jdims = j.dims().to_vec();
        let (d, i) = (jdims[jdims.len() - 2], jdims[jdims.len() - 1]);
        let o = z.dim(D::Minus1)?;
        let jw = match batch {
            None => j.reshape((j.elem_count() / i, i))?.matmul(&l.weight)?,
            Some(b) => {
                let npts = jdims[1];
                j.reshape((b, npts * d, i))?.matmul(&l.weight)?
            }
        };
        let mut jshape = jdims[..jdims.len() - 1].to_vec();
        jshape.push(o);
        let jw = jw.reshape(jshape)?;
        if k + 1 < n {
            let mask = z.gt(0.0)?.to_dtype(z.dtype())?.unsqueeze(D::Minus2)?;
            j = jw.broadcast_mul(&mask)?;
            h = z.relu()?;
        } else {
            j = jw;
            h = z;
        }
    }
    Ok((h, j))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::randn;
    use candle_core::{DType, Device, Var};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn layer(w: &[&[f64]], b: &[f64]) -> Result<Layer> {
        let dev = Device::Cpu;
        let rows: Vec<f64> = w.iter().flat_map(|r| r.iter().copied()).collect();
        Ok(Layer {
            weight: Tensor::from_vec(rows, (w.len(), w[0].len()), &dev)?,
            bias: Tensor::new(b, &dev)?,
        })
    }

    #[test]
    fn hand_computed_forward_and_gradient_of_known_field() -> Result<()> {
        // f(x, y) = relu(x) + relu(−x) + 2·relu(y) − 1 = |x| + 2·max(y, 0) − 1.
        let p = MlpParams {
            layers: vec![
                layer(&[&[1.0, -1.0, 0.0], &[0.0, 0.0, 1.0]], &[0.0, 0.0, 0.0])?,
                layer(&[&[1.0], &[1.0], &[2.0]], &[-1.0])?,
            ],
        };
        let pts = [[0.3f64, 0.5], [-0.7, 0.2], [0.4, -0.9], [-0.1, -0.3]];
        let x = Tensor::new(&pts, &Device::Cpu)?;
        let eye = Tensor::eye(2, DType::F64, &Device::Cpu)?
            .unsqueeze(0)?
            .repeat((4, 1, 1))?;
        let (y, j) = mlp_forward_with_jacobian(&p, &x, &eye)?;
        let y = y.to_vec2::<f64>()?;
        let j = j.to_vec3::<f64>()?;
        for (k, [a, b]) in pts.iter().enumerate() {
            assert!((y[k][0] - (a.abs() + 2.0 * b.max(0.0) - 1.0)).abs() < 1e-12);
            assert!((j[k][0][0] - a.signum()).abs() < 1e-12);
            assert!((j[k][1][0] - if *b > 0.0 { 2.0 } else { 0.0 }).abs() < 1e-12);
        }
        Ok(())
    }

    #[test]
    fn batched_equals_per_instance_shared() -> Result<()> {
        // Independent truth: run each instance with its own shared-weight MLP.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (b, n, dims) = (3, 5, [2usize, 4, 3, 1]);
        let mut layers = vec![];
        for w in dims.windows(2) {
            layers.push(Layer {
                weight: randn(&mut rng, (b, w[0], w[1]), 1.0)?,
                bias: randn(&mut rng, (b, w[1]), 1.0)?,
            });
        }
        let p = MlpParams { layers };
        assert_eq!(p.batch()?, Some(b));
        let x = randn(&mut rng, (b, n, 2), 1.0)?;
        let y = batched_mlp(&p, &x)?;
        assert_eq!(y.dims(), &[b, n, 1]);
        for i in 0..b {
            let pi = MlpParams {
                layers: p
                    .layers
                    .iter()
                    .map(|l| {
                        Ok(Layer {
                            weight: l.weight.get(i)?,
                            bias: l.bias.get(i)?,
                        })
                    })
                    .collect::<Result<Vec<_>>>()?,
            };
            let yi = mlp_forward(&pi, &x.get(i)?)?;
            let diff = (yi - y.get(i)?)?.abs()?.max_all()?.to_scalar::<f64>()?;
            assert!(diff < 1e-12);
        }
        assert!(batched_mlp(&p, &x.narrow(0, 0, 2)?).is_err());
        Ok(())
    }

    #[test]
    fn generated_mlp_gradients_match_central_differences() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (b, n, dims) = (2, 4, [2usize, 3, 2]);
        let mut vars = vec![];
        let mut layers = vec![];
        for w in dims.windows(2) {
            let wv = Var::from_tensor(&randn(&mut rng, (b, w[0], w[1]), 1.0)?)?;
            let bv = Var::from_tensor(&randn(&mut rng, (b, w[1]), 0.5)?)?;
            layers.push(Layer {
                weight: wv.as_tensor().clone(),
                bias: bv.as_tensor().clone(),
            });
            vars.push(wv);
            vars.push(bv);
        }
        let xv = Var::from_tensor(&randn(&mut rng, (b, n, 2), 1.0)?)?;
        vars.push(xv.clone());
        let probe = randn(&mut rng, (b, n, 2), 1.0)?;
        let p = MlpParams { layers };
        let f = || -> Result<Tensor> { (batched_mlp(&p, xv.as_tensor())? * &probe)?.sum_all() };
        crate::testing::check_gradients(&vars, f, 1e-6, 1e-6)?;
        Ok(())
    }

    #[test]
    fn forward_jacobian_matches_central_differences() -> Result<()> {
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (b, n, dims) = (2, 3, [3usize, 5, 4, 2]);
        let mut layers = vec![];
        for w in dims.windows(2) {
            layers.push(Layer {
                weight: randn(&mut rng, (b, w[0], w[1]), 1.0)?,
                bias: randn(&mut rng, (b, w[1]), 1.0)?,
            });
        }
        let p = MlpParams { layers };
        let x = randn(&mut rng, (b, n, 3), 1.0)?;
        let eye = Tensor::eye(3, DType::F64, &dev)?
            .reshape((1, 1, 3, 3))?
            .repeat((b, n, 1, 1))?;
        let (_, j) = mlp_forward_with_jacobian(&p, &x, &eye)?;
        assert_eq!(j.dims(), &[b, n, 3, 2]);
        let h = 1e-6;
        for i in 0..3 {
            let e = Tensor::eye(3, DType::F64, &dev)?
                .get(i)?
                .reshape((1, 1, 3))?;
            let xp = x.broadcast_add(&(&e * h)?)?;
            let xm = x.broadcast_sub(&(&e * h)?)?;
            let fd = ((mlp_forward(&p, &xp)? - mlp_forward(&p, &xm)?)? / (2.0 * h))?;
            let ji = j.narrow(2, i, 1)?.squeeze(2)?;
            let err = (fd - ji)?.abs()?.max_all()?.to_scalar::<f64>()?;
            assert!(err < 1e-6, "coordinate {i}: max error {err}");
        }
        Ok(())
    }
}
