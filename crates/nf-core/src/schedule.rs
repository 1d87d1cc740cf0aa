//! Coarse-to-fine schedules: the value α of the BARF mask (see [`crate::band_weight`]) as a
//! function of the training epoch, in the two forms the methods use.
//!
//! - Method A (grasp transfer), [`WindowSchedule`]: BARF's original progress window,
//!   α = (epoch/total − start)/(end − start)·L, with total = 2000, start = 0.1, end = 0.5
//!   (spec `method-grasp-transfer.md` §2.3): only raw xyz before epoch 200, all bands on from 1000.
//! - Method B (NFMP), [`RateSchedule`]: α = 2L·(epoch·epoch_scale)/period with period = 1000
//!   (spec `method-nfmp.md` §2.1): all L = 8 bands on at epoch 500. Deformation fields
//!   (L₂ = 2) are called with epoch × (L/L₂) ([`RateSchedule::deformation`]).
//!
//! α is not clamped: values below 0 or above L behave like 0 and L in the mask.

use serde::{Deserialize, Serialize};

/// Method A's schedule: α = (epoch/total_epochs − start)/(end − start)·L.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowSchedule {
    /// Epoch count the progress is measured against (2000 in method A).
    pub total_epochs: f64,
    /// Progress fraction at which band 0 starts to open (0.1).
    pub start: f64,
    /// Progress fraction at which all bands are open (0.5).
    pub end: f64,
}

impl Default for WindowSchedule {
    /// Method A's values: 2000 epochs, window [0.1, 0.5].
    fn default() -> Self {
        Self {
            total_epochs: 2000.0,
            start: 0.1,
            end: 0.5,
        }
    }
}

impl WindowSchedule {
    /// α at `epoch` for an encoding with `n_bands` bands.
    pub fn alpha(&self, epoch: f64, n_bands: usize) -> f64 {
        (epoch / self.total_epochs - self.start) / (self.end - self.start) * n_bands as f64
    }
}

/// Method B's schedule: α = 2L·(epoch·epoch_scale)/period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateSchedule {
    /// The epoch count in the formula (1000 in method B); all bands are on at period/2.
    pub period: f64,
    /// Multiplier applied to the epoch before the formula (1 for main fields, L/L₂ for
    /// deformation fields, 5 at NFMP inference, where the schedule is replayed 5× faster).
    pub epoch_scale: f64,
}

impl Default for RateSchedule {
    /// Method B's main-field values: period 1000, no epoch scaling.
    fn default() -> Self {
        Self {
            period: 1000.0,
            epoch_scale: 1.0,
        }
    }
}

impl RateSchedule {
    /// The schedule of a deformation field with `deform_bands` bands that accompanies a main
    /// field with `main_bands` bands: the epoch is scaled by `main_bands/deform_bands`, so
    /// its bands open at the same epochs as the main field's first bands.
    pub fn deformation(main_bands: usize, deform_bands: usize) -> Self {
        Self {
            period: 1000.0,
            epoch_scale: main_bands as f64 / deform_bands.max(1) as f64,
        }
    }

    /// α at `epoch` for an encoding with `n_bands` bands.
    pub fn alpha(&self, epoch: f64, n_bands: usize) -> f64 {
        2.0 * n_bands as f64 * epoch * self.epoch_scale / self.period
    }
}

/// Any coarse-to-fine schedule, for configuration files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Schedule {
    /// Every band fully on at every epoch (no coarse-to-fine).
    AllBands,
    /// Method A's [`WindowSchedule`].
    Window(WindowSchedule),
    /// Method B's [`RateSchedule`].
    Rate(RateSchedule),
}

impl Schedule {
    /// α at `epoch` for an encoding with `n_bands` bands.
    pub fn alpha(&self, epoch: f64, n_bands: usize) -> f64 {
        match self {
            Schedule::AllBands => n_bands as f64,
            Schedule::Window(s) => s.alpha(epoch, n_bands),
            Schedule::Rate(s) => s.alpha(epoch, n_bands),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::band_weight;

    #[test]
    fn window_schedule_matches_spec_epochs() {
        // Spec A: epochs < 200 raw only; band k ramps over 200+160k … 360+160k; all on at 1000.
        let s = WindowSchedule::default();
        assert!((s.alpha(200.0, 5) - 0.0).abs() < 1e-12);
        assert!((s.alpha(1000.0, 5) - 5.0).abs() < 1e-12);
        for k in 0..5 {
            let (a, b) = (200.0 + 160.0 * k as f64, 360.0 + 160.0 * k as f64);
            assert!(band_weight(s.alpha(a, 5), k).abs() < 1e-12);
            assert!((band_weight(s.alpha(b, 5), k) - 1.0).abs() < 1e-12);
            assert!((band_weight(s.alpha((a + b) / 2.0, 5), k) - 0.5).abs() < 1e-12);
        }
        assert_eq!(band_weight(s.alpha(150.0, 5), 0), 0.0);
    }

    #[test]
    fn rate_schedule_matches_spec_epochs() {
        // Spec B: L = 8, band k fully on at epoch 62.5·(k+1), all at 500; epoch 0 raw only.
        let s = RateSchedule::default();
        assert_eq!(s.alpha(0.0, 8), 0.0);
        assert!((s.alpha(500.0, 8) - 8.0).abs() < 1e-12);
        for k in 0..8 {
            let e = 62.5 * (k + 1) as f64;
            assert!((band_weight(s.alpha(e, 8), k) - 1.0).abs() < 1e-12);
            assert!(band_weight(s.alpha(e - 62.5, 8), k).abs() < 1e-12);
        }
        // Deformation (L₂ = 2) bands open at the epochs of the main field's bands 0 and 1.
        let d = RateSchedule::deformation(8, 2);
        assert!((band_weight(d.alpha(62.5, 2), 0) - 1.0).abs() < 1e-12);
        assert!((band_weight(d.alpha(125.0, 2), 1) - 1.0).abs() < 1e-12);
        assert!(band_weight(d.alpha(62.5, 2), 1).abs() < 1e-12);
        assert_eq!(Schedule::AllBands.alpha(3.0, 8), 8.0);
    }
}

#[cfg(test)]
mod serde_tests {
    use super::*;

    #[test]
    fn schedules_and_configs_round_trip_through_json() {
        let s = Schedule::Rate(RateSchedule::deformation(8, 2));
        let j = serde_json::to_string(&s).expect("serialise");
        assert!(j.contains("\"kind\":\"rate\""), "{j}");
        let back: Schedule = serde_json::from_str(&j).expect("parse");
        assert_eq!(back, s);
        let cfg = crate::FieldConfig {
            in_dim: 2,
            out_dim: 3,
            hidden: vec![256; 4],
            n_bands: 8,
            lipschitz: true,
        };
        let back: crate::FieldConfig =
            serde_json::from_str(&serde_json::to_string(&cfg).expect("serialise")).expect("parse");
        assert_eq!(back, cfg);
    }
}
