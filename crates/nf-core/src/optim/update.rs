//! The one Adam update kernel of the in-place optimisers ([`super::FusedAdam`],
//! [`super::HeadAdam`]): torch's arithmetic over `f32` slices, with subnormals flushed to zero
//! on the updating thread while it runs.

use super::AdamConfig;

/// Subnormal `f32`s flushed to zero on this thread while it lives (x86-64: the MXCSR's
/// flush-to-zero and denormals-are-zero bits), the previous mode restored on drop; nothing
/// elsewhere.
///
/// Adam's second moment is a running mean of g²: once gradients fall below ≈ 1e-19 (late in
/// training, on the hypernetwork heads' 52 M weights), g² and the decaying moments are
/// subnormal, and every operation on a subnormal takes a microcode assist of ~100 cycles. The
/// full-size grasp-transfer training slowed from 1.8 to 3.4 s per epoch by epoch 600, with
/// the Adam update at 53 % of the time (`docs/performance.md`). Flushing changes only values
/// below 1.2e-38: their share of an update, m / (√v + ε) with ε = 1e-8, is below 1e-30 and
/// vanishes in the rounding of θ, so the weights follow the same path (tested against an f64
/// reference).
struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

#[cfg(target_arch = "x86_64")]
impl FlushSubnormals {
    /// MXCSR bits: flush-to-zero (15) and denormals-are-zero (6).
    const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

    fn mxcsr() -> u32 {
        let mut x: u32 = 0;
        // SAFETY: `stmxcsr` stores the 32-bit MXCSR at the address of `x`, which is valid and
        // writable for 4 bytes; it changes no other state.
        unsafe {
            std::arch::asm!("stmxcsr [{p}]", p = in(reg) &mut x as *mut u32, options(nostack, preserves_flags));
        }
        x
    }

    fn set_mxcsr(x: u32) {
        // SAFETY: `ldmxcsr` loads the MXCSR from the address of `x` (valid for 4 bytes); the
        // values written are the saved mode or it with FTZ/DAZ set, both valid MXCSR values
        // (no reserved bit set), so no exception is raised.
        unsafe {
            std::arch::asm!("ldmxcsr [{p}]", p = in(reg) &x as *const u32, options(nostack, readonly, preserves_flags));
        }
    }

    fn new() -> Self {
        let saved = Self::mxcsr();
        Self::set_mxcsr(saved | Self::FTZ_DAZ);
        Self { saved }
    }
}

#[cfg(target_arch = "x86_64")]
impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        Self::set_mxcsr(self.saved);
    }
}

#[cfg(not(target_arch = "x86_64"))]
impl FlushSubnormals {
    fn new() -> Self {
        Self {}
    }
}

/// One Adam step at step count `t` of the elements θ with gradients `g` and moments `m`,
/// `v` (all the same length), in place.
pub(crate) fn adam_block(
    cfg: &AdamConfig,
    t: i32,
    theta: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    let _flush = FlushSubnormals::new();
    let (b1, b2) = (cfg.beta1 as f32, cfg.beta2 as f32);
    let bc1 = 1.0 - cfg.beta1.powi(t);
    let bc2 = 1.0 - cfg.beta2.powi(t);
    let (sqrt_bc2, step) = (bc2.sqrt() as f32, (cfg.lr / bc1) as f32);
    let (eps, wd) = (cfg.eps as f32, cfg.weight_decay as f32);
    for (((th, &gi), mi), vi) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let gi = if wd != 0.0 { gi + wd * *th } else { gi };
        *mi = b1 * *mi + (1.0 - b1) * gi;
        *vi = b2 * *vi + (1.0 - b2) * gi * gi;
        let denom = vi.sqrt() / sqrt_bc2 + eps;
        *th -= *mi / denom * step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_flushes_subnormals_only_inside_the_update() {
        // Gradients of 1e-20 make g² ≈ 1e-41, a subnormal; gradients of 1e-3 stay normal.
        // Independent truth: the same five Adam steps in f64 from the same inputs.
        let cfg = AdamConfig {
            lr: 1e-3,
            ..AdamConfig::default()
        };
        let n = 64;
        let g: Vec<f32> = (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    1e-20 * (1 + i) as f32
                } else {
                    1e-3 * (i as f32 - 30.5)
                }
            })
            .collect();
        let mut theta: Vec<f32> = (0..n).map(|i| 0.1 * (i as f32 - 20.5)).collect();
        let mut th64: Vec<f64> = theta.iter().map(|&x| x as f64).collect();
        let (mut m, mut v) = (vec![0f32; n], vec![0f32; n]);
        let (mut m64, mut v64) = (vec![0f64; n], vec![0f64; n]);
        #[cfg(target_arch = "x86_64")]
        let mode = FlushSubnormals::mxcsr();
        for t in 1..=5 {
            adam_block(&cfg, t, &mut theta, &g, &mut m, &mut v);
            for i in 0..n {
                let gi = g[i] as f64;
                m64[i] = cfg.beta1 * m64[i] + (1.0 - cfg.beta1) * gi;
                v64[i] = cfg.beta2 * v64[i] + (1.0 - cfg.beta2) * gi * gi;
                let mh = m64[i] / (1.0 - cfg.beta1.powi(t));
                let vh = v64[i] / (1.0 - cfg.beta2.powi(t));
                th64[i] -= cfg.lr * mh / (vh.sqrt() + cfg.eps);
            }
        }
        for i in 0..n {
            let tol = 1e-6 * th64[i].abs().max(1.0);
            assert!(
                (theta[i] as f64 - th64[i]).abs() <= tol,
                "θ[{i}] {} vs f64 {}",
                theta[i],
                th64[i]
            );
        }
        #[cfg(target_arch = "x86_64")]
        {
            // The tiny gradients' second moments were flushed (IEEE arithmetic would keep
            // ≈ 1e-43 there), and the thread's mode is back: a product that underflows to a
            // subnormal outside the update stays subnormal.
            for i in (0..n).step_by(2) {
                assert!(v64[i] > 0.0 && v64[i] < 1.2e-38, "{}", v64[i]);
                assert_eq!(v[i], 0.0, "v[{i}]");
            }
            assert_eq!(FlushSubnormals::mxcsr(), mode);
            let tiny = std::hint::black_box(1e-20f32) * std::hint::black_box(1e-20f32);
            assert!(tiny > 0.0 && tiny < f32::MIN_POSITIVE, "{tiny}");
        }
    }
}
