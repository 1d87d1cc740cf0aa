//! The scalar coefficients of the exp maps and Jacobians as functions of θ², accurate for every θ.
//!
//! Each coefficient is an entire function of θ² (except the inverse-Jacobian one, analytic for θ < 2π).
//! Below a threshold on θ² it is summed as its Taylor series in θ² (no division by θ, exact at θ = 0);
//! above it the closed form is used, where its cancellation error is a few ulps.
//! The thresholds and term counts are chosen so that the truncation error of the series at the threshold is below 1e-20
//! and the cancellation error of the closed form there is below 1e-14 (relative).

/// Below this θ² the coefficients A, B, C and sin(θ/2)/θ use their series.
pub(crate) const SERIES_THETA_SQ: f64 = 1.0;
/// Terms kept in the series of A, B, C and sin(θ/2)/θ (powers θ⁰ … θ²²).
pub(crate) const SERIES_TERMS: usize = 12;
/// Below this θ² the coefficients of the SE(3) Jacobian's Q block use their series (their closed forms cancel harder).
const Q_SERIES_THETA_SQ: f64 = 4.0;
/// Terms kept in the Q-block series.
const Q_SERIES_TERMS: usize = 16;
/// Below this θ² the inverse-Jacobian coefficient uses its Bernoulli series (radius of convergence θ = 2π).
const D_SERIES_THETA_SQ: f64 = 0.1;

/// Coefficients of Σₖ (−1)ᵏ xᵏ / (2k + offset)!, lowest power first, `n` terms (for the tensor exp map).
#[cfg_attr(not(feature = "tensor"), allow(dead_code))]
pub(crate) fn alternating_factorial_series(offset: usize, n: usize) -> Vec<f64> {
    let mut coefficients = Vec::with_capacity(n);
    let mut inv_factorial = 1.0;
    for i in 1..=offset {
        inv_factorial /= i as f64;
    }
    let mut sign = 1.0;
    for k in 0..n {
        coefficients.push(sign * inv_factorial);
        let m = (2 * k + offset) as f64;
        inv_factorial /= (m + 1.0) * (m + 2.0);
        sign = -sign;
    }
    coefficients
}

/// Evaluates Σ cₖ xᵏ by Horner's rule.
fn horner(coefficients: &[f64], x: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, &c| acc * x + c)
}

/// Σₖ (−1)ᵏ xᵏ/(2k + offset)! summed directly (term recurrence), `n` terms.
fn series(offset: usize, n: usize, x: f64) -> f64 {
    let mut term = 1.0;
    for i in 1..=offset {
        term /= i as f64;
    }
    let mut sum = 0.0;
    for k in 0..n {
        sum += term;
        let m = (2 * k + offset) as f64;
        term *= -x / ((m + 1.0) * (m + 2.0));
    }
    sum
}

/// A = sin θ / θ.
pub(crate) fn a(theta_sq: f64) -> f64 {
    if theta_sq < SERIES_THETA_SQ {
        series(1, SERIES_TERMS, theta_sq)
    } else {
        let theta = theta_sq.sqrt();
        theta.sin() / theta
    }
}

/// B = (1 − cos θ) / θ².
pub(crate) fn b(theta_sq: f64) -> f64 {
    if theta_sq < SERIES_THETA_SQ {
        series(2, SERIES_TERMS, theta_sq)
    } else {
        // 1 − cos θ = 2 sin²(θ/2) avoids the cancellation of the textbook form.
        let half_sin = (0.5 * theta_sq.sqrt()).sin();
        2.0 * half_sin * half_sin / theta_sq
    }
}

/// C = (θ − sin θ) / θ³.
pub(crate) fn c(theta_sq: f64) -> f64 {
    if theta_sq < SERIES_THETA_SQ {
        series(3, SERIES_TERMS, theta_sq)
    } else {
        let theta = theta_sq.sqrt();
        (theta - theta.sin()) / (theta_sq * theta)
    }
}

/// sin(θ/2) / θ, the factor of ω in the imaginary part of the unit quaternion exp(ω).
pub(crate) fn half_angle_sinc(theta_sq: f64) -> f64 {
    if theta_sq < SERIES_THETA_SQ {
        // sin(θ/2)/θ = ½ Σ (−1)ᵏ (θ²/4)ᵏ/(2k+1)!
        0.5 * series(1, SERIES_TERMS, 0.25 * theta_sq)
    } else {
        let theta = theta_sq.sqrt();
        (0.5 * theta).sin() / theta
    }
}

/// D = (1 − θ sin θ / (2 (1 − cos θ))) / θ², the coefficient of \[ω\]² in the inverse left Jacobian of SO(3).
///
/// Finite for θ < 2π, singular at θ = 2π (where the Jacobian itself is singular).
pub(crate) fn d(theta_sq: f64) -> f64 {
    if theta_sq < D_SERIES_THETA_SQ {
        // D = Σ_{n≥1} |B₂ₙ| θ^(2n−2)/(2n)! with the Bernoulli numbers B₂ … B₁₄.
        const BERNOULLI_SERIES: [f64; 7] = [
            1.0 / 12.0,
            1.0 / 720.0,
            1.0 / 30240.0,
            1.0 / 1209600.0,
            1.0 / 47900160.0,
            (691.0 / 2730.0) / 479001600.0,
            (7.0 / 6.0) / 87178291200.0,
        ];
        horner(&BERNOULLI_SERIES, theta_sq)
    } else {
        // θ sin θ / (2(1 − cos θ)) = (θ/2) cot(θ/2): the half-angle form stays exact at θ = π.
        let theta = theta_sq.sqrt();
        let (s, c) = (0.5 * theta).sin_cos();
        (1.0 - 0.5 * theta * c / s) / theta_sq
    }
}

/// (θ² + 2 cos θ − 2) / (2 θ⁴), a coefficient of the Q block of the SE(3) left Jacobian.
pub(crate) fn q2(theta_sq: f64) -> f64 {
    if theta_sq < Q_SERIES_THETA_SQ {
        series(4, Q_SERIES_TERMS, theta_sq)
    } else {
        let theta = theta_sq.sqrt();
        (theta_sq + 2.0 * theta.cos() - 2.0) / (2.0 * theta_sq * theta_sq)
    }
}

/// (2θ − 3 sin θ + θ cos θ) / (2 θ⁵), a coefficient of the Q block of the SE(3) left Jacobian.
pub(crate) fn q3(theta_sq: f64) -> f64 {
    if theta_sq < Q_SERIES_THETA_SQ {
        // Σⱼ (−1)ʲ (j + 1) θ²ʲ/(2j + 5)!
        let mut term = 1.0 / 120.0;
        let mut sum = 0.0;
        for j in 0..Q_SERIES_TERMS {
            sum += (j as f64 + 1.0) * term;
            let m = (2 * j + 5) as f64;
            term *= -theta_sq / ((m + 1.0) * (m + 2.0));
        }
        sum
    } else {
        let theta = theta_sq.sqrt();
        (2.0 * theta - 3.0 * theta.sin() + theta * theta.cos())
            / (2.0 * theta_sq * theta_sq * theta)
    }
}

#[cfg(test)]
mod tests {
    //! Series against closed forms where both are accurate (θ ∈ \[0.3, 3\]), and continuity at the thresholds.
    use super::*;

    fn check(name: &str, f: fn(f64) -> f64, closed: fn(f64) -> f64, thetas: &[f64], tol: f64) {
        for &theta in thetas {
            let got = f(theta * theta);
            let want = closed(theta);
            assert!(
                (got - want).abs() <= tol * want.abs().max(1e-300),
                "{name}(θ = {theta}): {got} vs closed form {want}"
            );
        }
    }

    #[test]
    fn coefficients_match_closed_forms() {
        let thetas = [
            0.3, 0.5, 0.9, 0.999, 1.0, 1.001, 1.5, 1.999, 2.0, 2.001, 2.5, 3.0,
        ];
        check("a", a, |t| t.sin() / t, &thetas, 1e-14);
        check("b", b, |t| (1.0 - t.cos()) / (t * t), &thetas, 1e-13);
        check("c", c, |t| (t - t.sin()) / (t * t * t), &thetas, 1e-12);
        check(
            "half_angle_sinc",
            half_angle_sinc,
            |t| (0.5 * t).sin() / t,
            &thetas,
            1e-14,
        );
        check(
            "d",
            d,
            |t| (1.0 - t * t.sin() / (2.0 * (1.0 - t.cos()))) / (t * t),
            &thetas,
            1e-11,
        );
        check(
            "q2",
            q2,
            |t| (t * t + 2.0 * t.cos() - 2.0) / (2.0 * t.powi(4)),
            &thetas,
            1e-10,
        );
        check(
            "q3",
            q3,
            |t| (2.0 * t - 3.0 * t.sin() + t * t.cos()) / (2.0 * t.powi(5)),
            &thetas,
            1e-9,
        );
    }

    #[test]
    fn coefficients_at_zero_are_the_taylor_constants() {
        assert_eq!(a(0.0), 1.0);
        assert_eq!(b(0.0), 0.5);
        assert_eq!(c(0.0), 1.0 / 6.0);
        assert_eq!(half_angle_sinc(0.0), 0.5);
        assert_eq!(d(0.0), 1.0 / 12.0);
        assert_eq!(q2(0.0), 1.0 / 24.0);
        assert_eq!(q3(0.0), 1.0 / 120.0);
    }

    #[test]
    fn d_is_continuous_at_its_threshold_and_finite_at_pi() {
        let below = d(D_SERIES_THETA_SQ * (1.0 - 1e-12));
        let above = d(D_SERIES_THETA_SQ);
        assert!((below - above).abs() < 1e-15, "{below} vs {above}");
        // At θ = π: D = 1/π² (cot(π/2) = 0).
        let at_pi = d(std::f64::consts::PI * std::f64::consts::PI);
        assert!((at_pi - 1.0 / (std::f64::consts::PI * std::f64::consts::PI)).abs() < 1e-15);
    }

    #[test]
    fn alternating_series_coefficients_are_inverse_factorials() {
        let c = alternating_factorial_series(3, 4);
        let want = [1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, -1.0 / 362880.0];
        for (g, w) in c.iter().zip(want) {
            assert!((g - w).abs() < 1e-18);
        }
    }
}
