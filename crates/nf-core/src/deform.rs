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
