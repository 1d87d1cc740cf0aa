//! Template + deformation composition f_z(x) = T(x + D_z(x)) (DIF-Net, Deng et al. 2021;
//! spec `method-nfmp.md` §2.3): a shared template T with a high-frequency encoding reads
//! points moved by a per-instance deformation D_z (generated weights, low-frequency encoding).

use candle_core::{D, Result, Tensor};

use crate::field::{Field, identity_jacobian};
use crate::mlp::MlpParams;

/// Evaluates T(x + D_z(x)).
///
/// `template`: own-weight field `d → out`; `deformation`: field `d → d` whose weights are
/// `deform_params` (batch B, e.g. from a hypernetwork); `x`: `(B, N, d)`.
/// Returns (`(B, N, out)`, Δx = D_z(x) `(B, N, d)`), the latter for the deformation
/// regulariser.
pub fn template_deform(
    template: &Field,
    deformation: &Field,
    deform_params: &MlpParams,
    x: &Tensor,
    alpha_template: f64,
    alpha_deform: f64,
) -> Result<(Tensor, Tensor)> {
    check(template, deformation, x)?;
    let dx = deformation.forward_generated(deform_params, x, alpha_deform)?;
    let y = template.forward(&(x + &dx)?, alpha_template)?;
    Ok((y, dx))
}

/// As [`template_deform`], plus ∂f/∂x `(B, N, d, out)` = (I + ∂D/∂x)·∂T/∂y (forward mode).
pub fn template_deform_with_input_grad(
    template: &Field,
    deformation: &Field,
    deform_params: &MlpParams,
    x: &Tensor,
    alpha_template: f64,
    alpha_deform: f64,
) -> Result<(Tensor, Tensor, Tensor)> {
    check(template, deformation, x)?;
    let (dx, jd) = deformation.forward_generated_with_input_grad(deform_params, x, alpha_deform)?;
    let moved = (x + &dx)?;
    // ∂(x + D)/∂x, laid out [i, j] = ∂moved_j/∂x_i, then chained into T.
    let jm = (identity_jacobian(x)? + jd)?;
    let (enc, je) = template
        .encoding()
        .forward_with_jacobian(&moved, alpha_template)?;
    let (b, n, d) = x.dims3()?;
    let e = enc.dim(D::Minus1)?;
    let je_x = jm
        .reshape((b * n, d, d))?
        .matmul(&je.reshape((b * n, d, e))?)?
        .reshape((b, n, d, e))?;
    let (y, jy) =
        crate::mlp::mlp_forward_with_jacobian(&template.effective_params()?, &enc, &je_x)?;
    Ok((y, dx, jy))
}

fn check(template: &Field, deformation: &Field, x: &Tensor) -> Result<()> {
    let (_, _, d) = x.dims3()?;
    let (tc, dc) = (template.config(), deformation.config());
    if tc.in_dim != d || dc.in_dim != d || dc.out_dim != d {
        candle_core::bail!(
            "template {}→{} and deformation {}→{} do not fit {d}-d points",
            tc.in_dim,
            tc.out_dim,
            dc.in_dim,
            dc.out_dim
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{FieldConfig, field};
    use crate::hypernet::{HyperNetworkConfig, hypernetwork};
    use crate::init::seeded_var_builder;
    use crate::testing::{check_gradients, randn};
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gradients_and_input_gradient_match_central_differences() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, &mut rng, DType::F64, &Device::Cpu);
        let tcfg = FieldConfig {
            in_dim: 2,
            out_dim: 1,
            hidden: vec![5],
            n_bands: 2,
            lipschitz: false,
        };
        let dcfg = FieldConfig {
            in_dim: 2,
            out_dim: 2,
            hidden: vec![4],
            n_bands: 1,
            lipschitz: true,
        };
        let template = field(&tcfg, vb.pp("template"))?;
        let deformation = field(&dcfg, vb.pp("deform"))?;
        let hcfg = HyperNetworkConfig {
            latent_dim: 2,
            hidden: vec![3],
        };
        let hyper = hypernetwork(&hcfg, &dcfg.layer_dims(), vb.pp("hyper"))?;
        for v in hyper.vars()? {
            let s = v.shape().clone();
            v.set(&randn(&mut rng, s, 0.3)?)?;
        }
        // Make the first Lipschitz bound active (softplus(−1.5) ≈ 0.2 < column sums).
        var_of_c(&deformation, 0)?.set(&Tensor::new(&[-1.5f64], &Device::Cpu)?)?;
        let z = Var::from_tensor(&randn(&mut rng, (2, 2), 1.0)?)?;
        let x = randn(&mut rng, (2, 4, 2), 0.5)?;
        let (p1, p2) = (
            randn(&mut rng, (2, 4, 1), 1.0)?,
            randn(&mut rng, (2, 4, 2), 1.0)?,
        );
        let (at, ad) = (1.6, 0.7);
        let f = || {
            let params = hyper.forward(z.as_tensor())?;
            let (y, dx) = template_deform(&template, &deformation, &params, &x, at, ad)?;
            (y * &p1)?.sum_all()? + (dx * &p2)?.sum_all()?
        };
        let mut vars = template.vars()?;
        vars.extend(
            deformation
                .bounds()
                .map(|b| b.c.clone())
                .unwrap_or_default()
                .iter()
                .map(|c| crate::init::var_of(c).expect("c is a var")),
        );
        vars.extend(hyper.vars()?);
        vars.push(z.clone());
        check_gradients(&vars, f, 1e-6, 1e-6)?;

        // Forward-mode ∂f/∂x against central differences in x.
        let params = hyper.forward(z.as_tensor())?;
        let (y, _, j) =
            template_deform_with_input_grad(&template, &deformation, &params, &x, at, ad)?;
        let (y2, _) = template_deform(&template, &deformation, &params, &x, at, ad)?;
        assert!((y - y2)?.abs()?.max_all()?.to_scalar::<f64>()? < 1e-12);
        let h = 1e-6;
        for i in 0..2 {
            let e = (Tensor::eye(2, DType::F64, &Device::Cpu)?
                .get(i)?
                .reshape((1, 1, 2))?
                * h)?;
            let (yp, _) = template_deform(
                &template,
                &deformation,
                &params,
                &x.broadcast_add(&e)?,
                at,
                ad,
            )?;
            let (ym, _) = template_deform(
                &template,
                &deformation,
                &params,
                &x.broadcast_sub(&e)?,
                at,
                ad,
            )?;
            let fd = ((yp - ym)? / (2.0 * h))?;
            let err = (fd - j.narrow(2, i, 1)?.squeeze(2)?)?
                .abs()?
                .max_all()?
                .to_scalar::<f64>()?;
            assert!(err < 1e-6, "∂f/∂x_{i}: error {err}");
        }
        Ok(())
    }

    fn var_of_c(f: &Field, k: usize) -> Result<Var> {
        match f.bounds() {
            Some(b) => crate::init::var_of(&b.c[k]),
            None => candle_core::bail!("no bounds"),
        }
    }
}
