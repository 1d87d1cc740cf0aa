//! Batched, differentiable SE(3) exp map on tensors (method spec §2.2) and the per-instance pose
//! with per-axis scale.
//!
//! Local to this crate until `lie::tensor` lands; same ⟨ω, u⟩ convention as [`crate::frames::se3_exp`].
//! A, B, C are evaluated by their Taylor series to θ²⁰ (10th order in θ², as the official code),
//! so θ = 0 needs no special case and gradients are smooth there.

use candle_core::{D, Tensor};

use crate::error::{Result, TensorContext};

/// Σ_{i=0..10} (−1)^i θ^{2i} / (2i + k)! evaluated at `theta2` `(b, 1)`.
fn taylor(theta2: &Tensor, k: usize) -> Result<Tensor> {
    let mut coeffs = Vec::with_capacity(11);
    for i in 0..=10usize {
        let mut f = 1.0f64;
        for j in 1..=(2 * i + k) {
            f *= j as f64;
        }
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        coeffs.push(sign / f);
    }
    // Horner in θ².
    let mut acc = (theta2.zeros_like().ctx("taylor zeros")? + coeffs[10]).ctx("taylor init")?;
    for i in (0..10).rev() {
        acc = ((acc * theta2).ctx("taylor mul")? + coeffs[i]).ctx("taylor add")?;
    }
    Ok(acc)
}

/// Skew matrices `(b, 3, 3)` of `w` `(b, 3)`.
fn skew(w: &Tensor) -> Result<Tensor> {
    let (b, _) = w.dims2().ctx("skew")?;
    let x = w.narrow(1, 0, 1).ctx("skew x")?;
    let y = w.narrow(1, 1, 1).ctx("skew y")?;
    let z = w.narrow(1, 2, 1).ctx("skew z")?;
    let o = x.zeros_like().ctx("skew zero")?;
    let row0 = Tensor::cat(&[&o, &z.neg().ctx("neg")?, &y], 1).ctx("skew row0")?;
    let row1 = Tensor::cat(&[&z, &o, &x.neg().ctx("neg")?], 1).ctx("skew row1")?;
    let row2 = Tensor::cat(&[&y.neg().ctx("neg")?, &x, &o], 1).ctx("skew row2")?;
    Tensor::stack(&[row0, row1, row2], 1)
        .ctx("skew stack")?
        .reshape((b, 3, 3))
        .ctx("skew reshape")
}

/// SE(3) exp of twists `xi` `(b, 6)` = ⟨ω, u⟩ → rotations `(b, 3, 3)` and translations `(b, 3)`.
pub fn se3_exp_tensor(xi: &Tensor) -> Result<(Tensor, Tensor)> {
    let (b, six) = xi.dims2().ctx("se3_exp xi")?;
    if six != 6 {
        return Err(crate::Error::Invalid(format!(
            "se3_exp: xi has shape {:?}, expected (b, 6)",
            xi.dims()
        )));
    }
    let w = xi.narrow(1, 0, 3).ctx("se3 w")?;
    let u = xi.narrow(1, 3, 3).ctx("se3 u")?;
    let theta2 = w.sqr().ctx("sqr")?.sum_keepdim(1).ctx("sum")?; // (b, 1)
    let a = taylor(&theta2, 1)?.reshape((b, 1, 1)).ctx("a")?;
    let bb = taylor(&theta2, 2)?.reshape((b, 1, 1)).ctx("b")?;
    let c = taylor(&theta2, 3)?.reshape((b, 1, 1)).ctx("c")?;
    let wx = skew(&w)?;
    let wx2 = wx.matmul(&wx).ctx("wx2")?;
    let eye = Tensor::eye(3, xi.dtype(), xi.device())
        .ctx("eye")?
        .unsqueeze(0)
        .ctx("eye")?;
    let r = eye
        .broadcast_add(&wx.broadcast_mul(&a).ctx("aw")?)
        .ctx("r1")?
        .add(&wx2.broadcast_mul(&bb).ctx("bw2")?)
        .ctx("r2")?;
    let v = eye
        .broadcast_add(&wx.broadcast_mul(&bb).ctx("bw")?)
        .ctx("v1")?
        .add(&wx2.broadcast_mul(&c).ctx("cw2")?)
        .ctx("v2")?;
    let t = v
        .matmul(&u.unsqueeze(D::Minus1).ctx("u")?)
        .ctx("vu")?
        .squeeze(D::Minus1)
        .ctx("t")?;
    Ok((r, t))
}

/// `x' = a ⊙ (R x + t)` for `points` `(b, n, 3)`, `rot` `(b, 3, 3)`, `trans` `(b, 3)`,
/// `scales` `(b, 3)` or `(b, 1)` (isotropic). Returns `(b, n, 3)`.
pub fn apply_pose(
    points: &Tensor,
    rot: &Tensor,
    trans: &Tensor,
    scales: &Tensor,
) -> Result<Tensor> {
    let (b, _, _) = points.dims3().ctx("apply_pose points")?;
    let rt = rot.transpose(1, 2).ctx("R^T")?;
    let x = points
        .matmul(&rt)
        .ctx("x R^T")?
        .broadcast_add(&trans.reshape((b, 1, 3)).ctx("t")?)
        .ctx("+t")?;
    let s = scales.unsqueeze(1).ctx("scale")?;
    x.broadcast_mul(&s).ctx("scale mul")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::se3_exp;
    use candle_core::{Device, Var};

    #[test]
    fn tensor_exp_matches_f64_exp() {
        let xis = [
            [0.3, -0.2, 0.5, 0.1, 0.4, -0.3],
            [0.0, 0.0, 0.0, 0.2, 0.0, 0.1],
            [1.2, 0.4, -0.9, -0.3, 0.2, 0.7],
        ];
        let flat: Vec<f32> = xis.iter().flatten().map(|&v| v as f32).collect();
        let t = Tensor::from_vec(flat, (3, 6), &Device::Cpu).unwrap();
        let (r, tr) = se3_exp_tensor(&t).unwrap();
        let r: Vec<Vec<Vec<f32>>> = r.to_vec3().unwrap();
        let tr: Vec<Vec<f32>> = tr.to_vec2().unwrap();
        for (i, xi) in xis.iter().enumerate() {
            let g = se3_exp(xi);
            let m = g.rotation.to_rotation_matrix();
            for a in 0..3 {
                for b in 0..3 {
                    assert!((r[i][a][b] as f64 - m[(a, b)]).abs() < 1e-5);
                }
                assert!((tr[i][a] as f64 - g.translation.vector[a]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn gradient_matches_central_differences() {
        // d/dξ of Σ (a ⊙ (R p + t)) · c, autograd vs central differences (f64 tensors).
        let dev = Device::Cpu;
        let xi0 = [0.4f64, -0.3, 0.2, 0.1, -0.2, 0.3];
        let p = Tensor::from_vec(vec![0.3f64, -0.1, 0.2, -0.4, 0.5, 0.1], (1, 2, 3), &dev).unwrap();
        let c = Tensor::from_vec(vec![1.0f64, 2.0, -1.0, 0.5, -0.3, 0.7], (1, 2, 3), &dev).unwrap();
        let scales = Tensor::from_vec(vec![1.1f64, 0.9, 1.3], (1, 3), &dev).unwrap();
        let f = |xi: &Tensor| -> Tensor {
            let (r, t) = se3_exp_tensor(xi).unwrap();
            let x = apply_pose(&p, &r, &t, &scales).unwrap();
            (x * &c).unwrap().sum_all().unwrap()
        };
        let var = Var::from_tensor(&Tensor::from_vec(xi0.to_vec(), (1, 6), &dev).unwrap()).unwrap();
        let y = f(var.as_tensor());
        let grads = y.backward().unwrap();
        let g: Vec<f64> = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let h = 1e-6;
        for k in 0..6 {
            let mut plus = xi0;
            let mut minus = xi0;
            plus[k] += h;
            minus[k] -= h;
            let yp: f64 = f(&Tensor::from_vec(plus.to_vec(), (1, 6), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let ym: f64 = f(&Tensor::from_vec(minus.to_vec(), (1, 6), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let fd = (yp - ym) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() < 1e-6,
                "component {k}: autograd {} vs fd {fd}",
                g[k]
            );
        }
    }
}
