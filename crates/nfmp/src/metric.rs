//! The trajectory metric of the official evaluation (spec §5.1): for one demonstration, the mean over
//! time of the Euclidean norm of the joint-error vector, in degrees; a test set reports the mean and
//! the worst of these.

use std::path::Path;

use crate::demo::Trajectory;
use crate::error::{Error, Result};

/// Mean over steps of ‖q̂_t − q_t‖₂, converted to degrees. Both trajectories must have the same steps and joints.
pub fn mean_joint_error_deg(pred: &Trajectory, truth: &Trajectory) -> Result<f64> {
    if pred.steps() != truth.steps() || pred.dof() != truth.dof() {
        return Err(Error::Trajectory {
            path: Path::new("<prediction>").to_path_buf(),
            message: format!(
                "{} steps of {} joints compared with {} steps of {}",
                pred.steps(),
                pred.dof(),
                truth.steps(),
                truth.dof()
            ),
        });
    }
    let mut acc = 0.0;
    for i in 0..pred.steps() {
        let e: f64 = pred
            .row(i)
            .iter()
            .zip(truth.row(i))
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        acc += e.sqrt();
    }
    Ok((acc / pred.steps() as f64).to_degrees())
}

/// Mean and worst (value, index) of per-scene errors; `None` for an empty list.
pub fn summarise(errors: &[f64]) -> Option<(f64, f64, usize)> {
    let (mut worst, mut at) = (f64::NEG_INFINITY, 0);
    for (i, &e) in errors.iter().enumerate() {
        if e > worst {
            worst = e;
            at = i;
        }
    }
    (!errors.is_empty()).then(|| (errors.iter().sum::<f64>() / errors.len() as f64, worst, at))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_offset_gives_its_norm_in_degrees() {
        let t = vec![0.0, 0.5, 1.0];
        let truth = Trajectory::new(t.clone(), vec![0.0; 6], 2).unwrap();
        // Error (0.03, 0.04) rad at every step: norm 0.05 rad.
        let pred = Trajectory::new(t, [0.03, 0.04].repeat(3), 2).unwrap();
        let e = mean_joint_error_deg(&pred, &truth).unwrap();
        assert!((e - 0.05 * 180.0 / std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(summarise(&[1.0, 3.0, 2.0]), Some((2.0, 3.0, 1)));
    }
}
