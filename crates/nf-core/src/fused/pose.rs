//! The per-instance pose-and-scale map of batched points, y = s ⊙ (R·x + t), as one candle op
//! (forward and backward with respect to x, R, t and s), for `f32` CPU tensors.
//!
//! This is grasp transfer's part → canonical map (`grasp_transfer::model::apply_pose`,
//! spec `method-grasp-transfer.md` §2.2: `x' = a ⊙ (R x + t)`) and, with s = 1,
//! `lie::tensor::transform_points`. Shapes: points `(B, N, 3)`, rotations `(B, 3, 3)`
//! (R[b, i, j] multiplies x_j into y_i), translations `(B, 3)`, scales `(B, 3)` per axis or
//! `(B, 1)` isotropic → `(B, N, 3)`.
//!
//! Backward, with g = ∂L/∂y and u = R·x + t:
//!
//! ```text
//! ∂L/∂x_nj = Σ_i R_ij s_i g_ni     ∂L/∂R_ij = s_i Σ_n g_ni x_nj
//! ∂L/∂t_i  = s_i Σ_n g_ni          ∂L/∂s_i  = Σ_n g_ni u_ni
//! ```
//!
//! R, t and s travel packed as one `(B, 15)` tensor (a `cat`, so candle routes their
//! gradients back); the per-instance sums are accumulated in `f64` over row parts in parallel.

use candle_core::{CpuStorage, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu::{SendPtr, cpu_f32, cpu_slice};

/// Rows per rayon task of the pose kernels.
pub const POSE_BLOCK_ROWS: usize = 2048;

/// Packed pose per instance: R row-major (9), t (3), s (3).
const POSE_P: usize = 15;

struct PoseOp {
    b: usize,
    n: usize,
}

#[inline(always)]
fn apply(pk: &[f32], x: &[f32], y: &mut [f32]) {
    for i in 0..3 {
        let u = pk[3 * i] * x[0] + pk[3 * i + 1] * x[1] + pk[3 * i + 2] * x[2] + pk[9 + i];
        y[i] = pk[12 + i] * u;
    }
}

impl candle_core::CustomOp2 for PoseOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-pose"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(xv), CpuStorage::F32(pv)) = (s1, s2) else {
            candle_core::bail!("fused pose: points and pose must be f32");
        };
        let x = cpu_slice(xv, l1, "points")?;
        let pose = cpu_slice(pv, l2, "pose")?;
        let (b, n) = (self.b, self.n);
        let mut out = vec![0.0f32; b * n * 3];
        let blocks_per = n.div_ceil(POSE_BLOCK_ROWS);
        let out_p = SendPtr(out.as_mut_ptr());
        (0..b * blocks_per).into_par_iter().for_each(|task| {
            let (bi, blk) = (task / blocks_per, task % blocks_per);
            let r0 = blk * POSE_BLOCK_ROWS;
            let r1 = (r0 + POSE_BLOCK_ROWS).min(n);
            let pk = &pose[bi * POSE_P..(bi + 1) * POSE_P];
            let base = (bi * n + r0) * 3;
            // SAFETY: this task alone writes rows r0..r1 of instance bi.
            let y = unsafe { std::slice::from_raw_parts_mut(out_p.ptr().add(base), (r1 - r0) * 3) };
            for (yr, xr) in y
                .chunks_exact_mut(3)
                .zip(x[base..base + (r1 - r0) * 3].chunks_exact(3))
            {
                apply(pk, xr, yr);
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b, n, 3))))
    }

    fn bwd(
        &self,
        points: &Tensor,
        pose: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (b, n) = (self.b, self.n);
        let grad = grad_res.contiguous()?;
        let want_x = points.track_op();
        let want_p = pose.track_op();
        let mut gx = if want_x {
            vec![0.0f32; b * n * 3]
        } else {
            vec![]
        };
        let blocks_per = n.div_ceil(POSE_BLOCK_ROWS).max(1);
        // Per task: Σ g x_j ⊗ (9), Σ g (3), Σ g u (3), in f64.
        let mut partial = vec![0.0f64; b * blocks_per * POSE_P];
        {
            let (xs, xl) = points.storage_and_layout();
            let (ps, pl) = pose.storage_and_layout();
            let (gs, gl) = grad.storage_and_layout();
            let x = cpu_f32(&xs, xl, "points")?;
            let pk_all = cpu_f32(&ps, pl, "pose")?;
            let g = cpu_f32(&gs, gl, "pose gradient")?;
            let gx_p = SendPtr(gx.as_mut_ptr());
            partial
                .par_chunks_mut(POSE_P)
                .enumerate()
                .for_each(|(task, acc)| {
                    let (bi, blk) = (task / blocks_per, task % blocks_per);
                    let r0 = blk * POSE_BLOCK_ROWS;
                    let r1 = (r0 + POSE_BLOCK_ROWS).min(n);
                    let pk = &pk_all[bi * POSE_P..(bi + 1) * POSE_P];
                    for r in r0..r1 {
                        let o = (bi * n + r) * 3;
                        let (xr, gr) = (&x[o..o + 3], &g[o..o + 3]);
                        if want_x {
                            for j in 0..3 {
                                let mut v = 0.0f32;
                                for i in 0..3 {
                                    v += pk[3 * i + j] * pk[12 + i] * gr[i];
                                }
                                // SAFETY: this task alone writes rows r0..r1 of instance bi.
                                unsafe { *gx_p.ptr().add(o + j) = v };
                            }
                        }
                        if want_p {
                            for i in 0..3 {
                                let gi = gr[i] as f64;
                                let u = pk[3 * i] * xr[0]
                                    + pk[3 * i + 1] * xr[1]
                                    + pk[3 * i + 2] * xr[2]
                                    + pk[9 + i];
                                for j in 0..3 {
                                    acc[3 * i + j] += gi * xr[j] as f64;
                                }
                                acc[9 + i] += gi;
                                acc[12 + i] += gi * u as f64;
                            }
                        }
                    }
                });
        }
        let dev = points.device();
        let gx = if want_x {
            Some(Tensor::from_vec(gx, (b, n, 3), dev)?)
        } else {
            None
        };
        let gp = if want_p {
            let pk_all = pose.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            let mut gp = vec![0.0f32; b * POSE_P];
            for bi in 0..b {
                let mut sum = [0.0f64; POSE_P];
                for blk in 0..blocks_per {
                    let a = &partial[(bi * blocks_per + blk) * POSE_P..][..POSE_P];
                    for (s, v) in sum.iter_mut().zip(a) {
                        *s += v;
                    }
                }
                let s = &pk_all[bi * POSE_P + 12..bi * POSE_P + 15];
                let d = &mut gp[bi * POSE_P..(bi + 1) * POSE_P];
                for i in 0..3 {
                    for j in 0..3 {
                        d[3 * i + j] = (s[i] as f64 * sum[3 * i + j]) as f32;
                    }
                    d[9 + i] = (s[i] as f64 * sum[9 + i]) as f32;
                    d[12 + i] = sum[12 + i] as f32;
                }
            }
            Some(Tensor::from_vec(gp, (b, POSE_P), dev)?)
        } else {
            None
        };
        Ok((gx, gp))
    }
}

fn check_pose(points: &Tensor, rot: &Tensor, trans: &Tensor, scale: &Tensor) -> Result<usize> {
    let (b, _, three) = points.dims3()?;
    let ok = three == 3
        && rot.dims() == [b, 3, 3]
        && trans.dims() == [b, 3]
        && (scale.dims() == [b, 3] || scale.dims() == [b, 1]);
    if !ok {
        candle_core::bail!(
            "pose transform: points {:?}, rotations {:?}, translations {:?}, scales {:?}; \
             expected (B, N, 3), (B, 3, 3), (B, 3), (B, 3) or (B, 1)",
            points.dims(),
            rot.dims(),
            trans.dims(),
            scale.dims()
        );
    }
    Ok(b)
}

/// y = s ⊙ (R·x + t) per instance from candle's plain ops (the reference composition).
/// Shapes as [`pose_transform`].
pub fn pose_transform_plain(
    points: &Tensor,
    rot: &Tensor,
    trans: &Tensor,
    scale: &Tensor,
) -> Result<Tensor> {
    check_pose(points, rot, trans, scale)?;
    points
        .matmul(&rot.transpose(1, 2)?)?
        .broadcast_add(&trans.unsqueeze(1)?)?
        .broadcast_mul(&scale.unsqueeze(1)?)
}

/// y = s ⊙ (R·x + t) per instance as one fused op (see the module docs).
///
/// `points` `(B, N, 3)`, `rot` `(B, 3, 3)`, `trans` `(B, 3)`, `scale` `(B, 3)` or `(B, 1)` →
/// `(B, N, 3)`; differentiable with respect to all four. Non-`f32` or non-CPU tensors run
/// [`pose_transform_plain`] (call it directly for the plain ops on any tensor).
pub fn pose_transform(
    points: &Tensor,
    rot: &Tensor,
    trans: &Tensor,
    scale: &Tensor,
) -> Result<Tensor> {
    let b = check_pose(points, rot, trans, scale)?;
    let all = [points, rot, trans, scale];
    let fusable = all
        .iter()
        .all(|t| t.dtype() == DType::F32 && t.device().is_cpu());
    let n = points.dims()[1];
    if !fusable || b == 0 || n == 0 {
        return pose_transform_plain(points, rot, trans, scale);
    }
    let s3 = if scale.dims()[1] == 1 {
        scale.broadcast_as((b, 3))?
    } else {
        scale.clone()
    };
    let packed =
        Tensor::cat(&[&rot.reshape((b, 9))?, trans, &s3.contiguous()?], 1)?.contiguous()?;
    points.contiguous()?.apply_op2(&packed, PoseOp { b, n })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::{rand_t, rel_err};
    use candle_core::Var;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Fused against the plain composition: values to 1e-5 and gradients of Σ probe·y with
    /// respect to points, R, t and s to 1e-4 (relative to the largest magnitude), for B = 16
    /// with N = 2000 (the hyper-sdf case), B = 1 with N spanning several blocks, isotropic
    /// (B, 1) scales, and points that do not track gradients (the grasp-transfer data).
    #[test]
    fn fused_pose_matches_plain_values_and_gradients() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let cases: [(usize, usize, usize, bool); 4] = [
            (16, 2000, 3, true),
            (1, 2 * POSE_BLOCK_ROWS + 3, 3, true),
            (5, 9, 1, true),
            (32, 1000, 1, false),
        ];
        for (b, n, sdim, x_var) in cases {
            let x = Var::from_tensor(&rand_t(&mut rng, &[b, n, 3], 0.5)?)?;
            // A general (not orthogonal) 3×3 matrix checks the index convention fully.
            let r = Var::from_tensor(&rand_t(&mut rng, &[b, 3, 3], 1.0)?)?;
            let t = Var::from_tensor(&rand_t(&mut rng, &[b, 3], 0.3)?)?;
            let s = Var::from_tensor(&(rand_t(&mut rng, &[b, sdim], 0.3)? + 1.0)?)?;
            let xt = if x_var {
                x.as_tensor().clone()
            } else {
                x.as_tensor().detach()
            };
            let yf = pose_transform(&xt, r.as_tensor(), t.as_tensor(), s.as_tensor())?;
            let yp = pose_transform_plain(&xt, r.as_tensor(), t.as_tensor(), s.as_tensor())?;
            assert_eq!(yf.dims(), &[b, n, 3]);
            let e = rel_err(&yf, &yp)?;
            assert!(e < 1e-5, "b={b} n={n}: values rel err {e}");
            let probe = rand_t(&mut rng, &[b, n, 3], 1.0)?;
            let gf = (yf * &probe)?.sum_all()?.backward()?;
            let gp = (yp * &probe)?.sum_all()?.backward()?;
            let mut vars = vec![("R", &r), ("t", &t), ("s", &s)];
            if x_var {
                vars.push(("x", &x));
            } else {
                assert!(gf.get(x.as_tensor()).is_none());
            }
            for (name, v) in vars {
                let a = gf.get(v.as_tensor()).expect("fused grad");
                let bb = gp.get(v.as_tensor()).expect("plain grad");
                assert_eq!(a.dims(), v.dims());
                let e = rel_err(a, bb)?;
                assert!(e < 1e-4, "b={b} n={n} sdim={sdim}: {name} grad rel err {e}");
            }
        }
        Ok(())
    }

    /// A hand case: R = rotation by 90° about z, t = (1, 0, 0), s = (2, 1, 1), x = (1, 0, 0):
    /// R x = (0, 1, 0), + t = (1, 1, 0), ⊙ s = (2, 1, 0).
    #[test]
    fn hand_computed_pose() -> Result<()> {
        let dev = candle_core::Device::Cpu;
        let r = Tensor::new(&[[[0f32, -1., 0.], [1., 0., 0.], [0., 0., 1.]]], &dev)?;
        let t = Tensor::new(&[[1f32, 0., 0.]], &dev)?;
        let s = Tensor::new(&[[2f32, 1., 1.]], &dev)?;
        let x = Tensor::new(&[[[1f32, 0., 0.]]], &dev)?;
        let y = pose_transform(&x, &r, &t, &s)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        assert_eq!(y, vec![2.0, 1.0, 0.0]);
        let bad = Tensor::zeros((1, 3, 4), DType::F32, &dev)?;
        assert!(pose_transform(&x, &bad, &t, &s).is_err());
        Ok(())
    }
}
