//! A batched, differentiable SE(3) exp map on candle tensors (feature `tensor`), and the point transform it feeds.
//!
//! This is what grasp transfer optimises per instance: a twist ξ = ⟨ω, t⟩ per batch row (the same order as
//! [`crate::se3`]) goes through [`se3_exp`] to a `(batch, 3, 4)` block `[R | p]`, and [`transform_points`] maps points
//! with it; gradients flow back to the twists through ordinary candle ops.
//!
//! # Small angles and gradients
//! The coefficients A = sin θ/θ, B = (1 − cos θ)/θ², C = (θ − sin θ)/θ³ are computed from θ² = ‖ω‖²:
//! below θ² = 1 as Taylor series in θ² (Horner; 7 terms for `f32`, 12 for `f64`, truncation below the dtype's ε),
//! above it in closed form, joined by `where_cond`. Each branch sees a *safe* copy of θ² (0 in the series
//! branch where the closed form is used, 1 in the closed form where the series is used), so no branch ever evaluates
//! √0 or 1/0 and `where_cond`'s backward never multiplies an infinite derivative by zero: the gradient at exactly
//! θ = 0 is finite and correct (it comes from the \[ω\] terms, d θ²/dω = 2ω = 0 there).
//!
//! Non-finite twists are not checked here (that would force a device synchronisation per call): they propagate to the
//! output like any tensor arithmetic. Callers optimising twists should check their loss for finiteness.
//!
//! Shapes are checked at the top of every function; all inputs of one call must share a dtype (`f32` or `f64`) and a
//! device.

use candle_core::{DType, Device, Result, Tensor, bail};

use crate::{Isometry3, Matrix4, coefficients, se3};

/// Terms of the Taylor series in θ² for a dtype: enough that the truncation error at θ² = 1 is below its ε.
fn series_terms(dtype: DType) -> usize {
    match dtype {
        // 1/(2·7 + 1)! ≈ 8e-13 ≪ 1.2e-7.
        DType::F32 => 7,
        _ => coefficients::SERIES_TERMS,
    }
}

fn check_float(t: &Tensor, what: &str) -> Result<()> {
    match t.dtype() {
        DType::F32 | DType::F64 => Ok(()),
        other => bail!("lie::tensor: {what} has dtype {other:?}, expected f32 or f64"),
    }
}

/// Σₖ cₖ xᵏ by Horner's rule on a tensor (coefficients lowest power first).
fn horner(coefficients: &[f64], x: &Tensor) -> Result<Tensor> {
    let (last, rest) = coefficients
        .split_last()
        .expect("invariant: a series has at least one term");
    let mut acc = x.zeros_like()?.affine(1.0, *last)?;
    for &c in rest.iter().rev() {
        acc = acc.mul(x)?.affine(1.0, c)?;
    }
    Ok(acc)
}

/// The coefficients (A, B, C) of the exp map, each `(batch, 1)`, from θ² `(batch, 1)`.
fn exp_coefficients(theta_sq: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
    let n = series_terms(theta_sq.dtype());
    let small = theta_sq.lt(coefficients::SERIES_THETA_SQ)?;
    let zeros = theta_sq.zeros_like()?;
    let ones = theta_sq.ones_like()?;
    // Safe inputs: each branch only ever sees values where it is accurate and differentiable.
    let x_series = small.where_cond(theta_sq, &zeros)?;
    let x_closed = small.where_cond(&ones, theta_sq)?;
    let theta = x_closed.sqrt()?;
    let (sin, cos) = (theta.sin()?, theta.cos()?);

    let series = |offset| {
        horner(
            &coefficients::alternating_factorial_series(offset, n),
            &x_series,
        )
    };
    let a_closed = sin.div(&theta)?;
    let b_closed = cos.affine(-1.0, 1.0)?.div(&x_closed)?;
    let c_closed = theta.sub(&sin)?.div(&x_closed.mul(&theta)?)?;
    let a = small.where_cond(&series(1)?, &a_closed)?;
    let b = small.where_cond(&series(2)?, &b_closed)?;
    let c = small.where_cond(&series(3)?, &c_closed)?;
    Ok((a, b, c))
}

/// The rotations R `(batch, 3, 3)` and translations p = V t `(batch, 3)` of exp(ξ) for twists `(batch, 6)` ⟨ω, t⟩.
///
/// The same map as [`se3_exp`], returned in two parts.
pub fn se3_exp_parts(twists: &Tensor) -> Result<(Tensor, Tensor)> {
    let (batch, six) = twists.dims2()?;
    if six != 6 {
        bail!(
            "lie::tensor::se3_exp: twists have shape {:?}, expected (batch, 6) <omega, t>",
            twists.dims()
        );
    }
    check_float(twists, "twists")?;
    let omega = twists.narrow(1, 0, 3)?;
    let t = twists.narrow(1, 3, 3)?;
    let theta_sq = omega.sqr()?.sum_keepdim(1)?; // (batch, 1)
    let (a, b, c) = exp_coefficients(&theta_sq)?;
    let (a, b, c) = (
        a.reshape((batch, 1, 1))?,
        b.reshape((batch, 1, 1))?,
        c.reshape((batch, 1, 1))?,
    );

    let w = hat(&omega)?; // (batch, 3, 3)
    let eye = Tensor::eye(3, twists.dtype(), twists.device())?.unsqueeze(0)?;
    // [ω]² = ω ωᵀ − θ² I: elementwise, no batched matmul.
    let outer = omega.unsqueeze(2)?.broadcast_mul(&omega.unsqueeze(1)?)?;
    let w_sq = outer.sub(&eye.broadcast_mul(&theta_sq.reshape((batch, 1, 1))?)?)?;
    let r = eye
        .broadcast_add(&w.broadcast_mul(&a)?)?
        .add(&w_sq.broadcast_mul(&b)?)?;
    let v = eye
        .broadcast_add(&w.broadcast_mul(&b)?)?
        .add(&w_sq.broadcast_mul(&c)?)?;
    let p = v.matmul(&t.unsqueeze(2)?)?.squeeze(2)?;
    Ok((r, p))
}

/// The batched SE(3) exp map: twists `(batch, 6)` ⟨ω, t⟩ (`f32` or `f64`) → `(batch, 3, 4)` blocks `[R | p]` of the
/// poses exp(ξ), differentiable with respect to the twists (also at θ = 0; see the module docs).
///
/// Row i equals [`se3::exp`] of twist i.
pub fn se3_exp(twists: &Tensor) -> Result<Tensor> {
    let (r, p) = se3_exp_parts(twists)?;
    Tensor::cat(&[&r, &p.unsqueeze(2)?], 2)
}

/// The inverse poses exp(ξ)⁻¹ = exp(−ξ) as `(batch, 3, 4)` blocks, for twists `(batch, 6)`.
pub fn se3_exp_inverse(twists: &Tensor) -> Result<Tensor> {
    se3_exp(&twists.neg()?)
}

/// The skew-symmetric matrices \[ω\] `(batch, 3, 3)` of rotation vectors `(batch, 3)`.
pub fn hat(omega: &Tensor) -> Result<Tensor> {
    let (batch, three) = omega.dims2()?;
    if three != 3 {
        bail!(
            "lie::tensor::hat: omega has shape {:?}, expected (batch, 3)",
            omega.dims()
        );
    }
    let x = omega.narrow(1, 0, 1)?;
    let y = omega.narrow(1, 1, 1)?;
    let z = omega.narrow(1, 2, 1)?;
    let o = x.zeros_like()?;
    let entries = [&o, &z.neg()?, &y, &z, &o, &x.neg()?, &y.neg()?, &x, &o];
    Tensor::cat(&entries, 1)?.reshape((batch, 3, 3))
}

fn check_rot_trans(rot_trans: &Tensor, what: &str) -> Result<usize> {
    let (batch, three, four) = rot_trans.dims3()?;
    if (three, four) != (3, 4) {
        bail!(
            "lie::tensor::{what}: rot_trans has shape {:?}, expected (batch, 3, 4) [R | p]",
            rot_trans.dims()
        );
    }
    check_float(rot_trans, "rot_trans")?;
    Ok(batch)
}

/// Points mapped by poses: `rot_trans` `(batch, 3, 4)` blocks `[R | p]` of `a_from_b`, `points` `(batch, n, 3)` in
/// frame b → `(batch, n, 3)` in frame a, x_a = R x_b + p. Differentiable in both arguments.
pub fn transform_points(rot_trans: &Tensor, points: &Tensor) -> Result<Tensor> {
    let batch = check_rot_trans(rot_trans, "transform_points")?;
    let (batch_p, _n, three) = points.dims3()?;
    if batch_p != batch || three != 3 {
        bail!(
            "lie::tensor::transform_points: points have shape {:?}, expected ({batch}, n, 3) to match rot_trans {:?}",
            points.dims(),
            rot_trans.dims()
        );
    }
    if points.dtype() != rot_trans.dtype() {
        bail!(
            "lie::tensor::transform_points: points are {:?} but rot_trans is {:?}",
            points.dtype(),
            rot_trans.dtype()
        );
    }
    let r = rot_trans.narrow(2, 0, 3)?.contiguous()?;
    let p = rot_trans.narrow(2, 3, 1)?.transpose(1, 2)?; // (batch, 1, 3)
    // Rows are points: x_aᵀ = x_bᵀ Rᵀ + pᵀ.
    points
        .contiguous()?
        .matmul(&r.transpose(1, 2)?)?
        .broadcast_add(&p)
}

/// The inverse blocks `[Rᵀ | −Rᵀ p]` `(batch, 3, 4)` of `rot_trans` `(batch, 3, 4)` (`a_from_b` → `b_from_a`).
pub fn invert_rot_trans(rot_trans: &Tensor) -> Result<Tensor> {
    check_rot_trans(rot_trans, "invert_rot_trans")?;
    let r_t = rot_trans.narrow(2, 0, 3)?.transpose(1, 2)?.contiguous()?;
    let p = rot_trans.narrow(2, 3, 1)?.contiguous()?;
    let p_inv = r_t.matmul(&p)?.neg()?;
    Tensor::cat(&[&r_t, &p_inv], 2)
}

/// Poses as a `(batch, 3, 4)` tensor of blocks `[R | p]` in `dtype` on `device` (the f64 → tensor crossing).
pub fn rot_trans_from_isometries(
    poses: &[Isometry3<f64>],
    dtype: DType,
    device: &Device,
) -> Result<Tensor> {
    let mut data = Vec::with_capacity(poses.len() * 12);
    for pose in poses {
        let m = se3::to_matrix(pose);
        for row in 0..3 {
            for col in 0..4 {
                data.push(m[(row, col)]);
            }
        }
    }
    Tensor::from_vec(data, (poses.len(), 3, 4), device)?.to_dtype(dtype)
}

/// Poses from a `(batch, 3, 4)` tensor of blocks `[R | p]` (the tensor → f64 crossing), each validated by
/// [`se3::from_matrix`] (finite, orthonormal within [`se3::DEFAULT_MATRIX_TOLERANCE`], determinant +1).
pub fn isometries_from_rot_trans(rot_trans: &Tensor) -> Result<Vec<Isometry3<f64>>> {
    check_rot_trans(rot_trans, "isometries_from_rot_trans")?;
    let blocks = rot_trans.to_dtype(DType::F64)?.to_vec3::<f64>()?;
    blocks
        .iter()
        .enumerate()
        .map(|(i, block)| {
            let mut m = Matrix4::identity();
            for row in 0..3 {
                for col in 0..4 {
                    m[(row, col)] = block[row][col];
                }
            }
            se3::from_matrix(&m).map_err(|e| {
                candle_core::Error::Msg(format!("lie::tensor: pose {i} of the batch: {e}"))
            })
        })
        .collect()
}

/// The twists `(batch, 6)` of poses, in `dtype` on `device`: [`se3::log`] row by row (for initialising optimised twists).
///
/// # Panics
/// If a pose is non-finite (see [`se3::log`]).
pub fn twists_from_isometries(
    poses: &[Isometry3<f64>],
    dtype: DType,
    device: &Device,
) -> Result<Tensor> {
    let data: Vec<f64> = poses
        .iter()
        .flat_map(|p| se3::log(p).iter().copied().collect::<Vec<_>>())
        .collect();
    Tensor::from_vec(data, (poses.len(), 6), device)?.to_dtype(dtype)
}
