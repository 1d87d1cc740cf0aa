//! Positional encoding with the BARF coarse-to-fine mask (method spec §2.3).
//!
//! Features per coordinate: L sines then L cosines at frequencies 2^k π; the network input is
//! `xyz ⊕ PE(xyz)`, width 3 + 6L. Band k is weighted by `(1 − cos(π·clamp(α − k, 0, 1)))/2`
//! with `α = (progress − 0.1)/0.4 · L`, where `progress = epoch / epochs` (the official code
//! divides by 2000, its epoch count): only xyz for the first 10 % of training, all bands on
//! from 50 %.
//! Local to this crate until `nf-core`'s encoding lands.

use candle_core::{D, Tensor};

use crate::error::{Result, TensorContext};

/// Band weights for `bands` frequency bands at training progress `progress` ∈ [0, 1].
pub fn band_weights(bands: usize, progress: f64) -> Vec<f64> {
    let alpha = (progress - 0.1) / 0.4 * bands as f64;
    (0..bands)
        .map(|k| {
            let x = (alpha - k as f64).clamp(0.0, 1.0);
            (1.0 - (std::f64::consts::PI * x).cos()) / 2.0
        })
        .collect()
}

/// `points` `(b, n, 3)` → `(b, n, 3 + 6·bands)`: `[x, y, z, sin(2^0 π x) … sin(2^{L−1} π x),
/// cos(2^0 π x) … , sin(… y) …]`, masked by [`band_weights`].
pub fn positional_encoding(points: &Tensor, bands: usize, progress: f64) -> Result<Tensor> {
    let (b, n, three) = points.dims3().ctx("pe points")?;
    if three != 3 {
        return Err(crate::Error::Invalid(format!(
            "pe: points have shape {:?}",
            points.dims()
        )));
    }
    let dev = points.device();
    let dtype = points.dtype();
    let freqs: Vec<f64> = (0..bands)
        .map(|k| 2f64.powi(k as i32) * std::f64::consts::PI)
        .collect();
    let freqs = Tensor::new(freqs.as_slice(), dev)
        .ctx("pe freqs")?
        .to_dtype(dtype)
        .ctx("pe dtype")?
        .reshape((1, 1, 1, bands))
        .ctx("pe freqs reshape")?;
    let w = band_weights(bands, progress);
    let mut w2 = w.clone();
    w2.extend_from_slice(&w);
    let mask = Tensor::new(w2.as_slice(), dev)
        .ctx("pe mask")?
        .to_dtype(dtype)
        .ctx("pe mask dtype")?
        .reshape((1, 1, 1, 2 * bands))
        .ctx("pe mask reshape")?;
    let xf = points
        .unsqueeze(D::Minus1)
        .ctx("pe unsqueeze")?
        .broadcast_mul(&freqs)
        .ctx("pe mul")?; // (b, n, 3, L)
    let enc = Tensor::cat(&[xf.sin().ctx("sin")?, xf.cos().ctx("cos")?], 3)
        .ctx("pe cat")?
        .broadcast_mul(&mask)
        .ctx("pe mask mul")?
        .reshape((b, n, 6 * bands))
        .ctx("pe reshape")?;
    Tensor::cat(&[points, &enc], 2).ctx("pe concat xyz")
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn schedule_matches_the_spec_epochs() {
        // Spec §2.3 with 2000 epochs: < 200 only xyz; band k ramps over 200+160k … 360+160k.
        assert!(band_weights(5, 199.0 / 2000.0).iter().all(|&w| w == 0.0));
        let w = band_weights(5, 280.0 / 2000.0); // middle of band 0's ramp
        assert!((w[0] - 0.5).abs() < 1e-12 && w[1] == 0.0);
        let w = band_weights(5, 1000.0 / 2000.0);
        assert!(w.iter().all(|&x| (x - 1.0).abs() < 1e-12));
        let w = band_weights(5, 520.0 / 2000.0); // band 1 done, band 2 starts
        assert!((w[1] - 1.0).abs() < 1e-12 && w[2].abs() < 1e-12);
    }

    #[test]
    fn layout_is_xyz_then_per_coordinate_sines_and_cosines() {
        let p = Tensor::from_vec(vec![0.1f32, -0.2, 0.3], (1, 1, 3), &Device::Cpu).unwrap();
        let e: Vec<f32> = positional_encoding(&p, 2, 1.0)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(e.len(), 15);
        let pi = std::f64::consts::PI;
        let y = -0.2f64;
        // Coordinate y block starts at 3 + 4: [sin(πy), sin(2πy), cos(πy), cos(2πy)].
        let expect = [
            (pi * y).sin(),
            (2.0 * pi * y).sin(),
            (pi * y).cos(),
            (2.0 * pi * y).cos(),
        ];
        for (k, v) in expect.iter().enumerate() {
            assert!((e[7 + k] as f64 - v).abs() < 1e-6);
        }
        assert!((e[1] - (-0.2)).abs() < 1e-7);
    }
}
