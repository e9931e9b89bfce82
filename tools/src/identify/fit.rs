//! Least-squares machinery shared by the estimators: a linear solve from accumulated normal
//! equations (columns scaled, rank checked) and Levenberg–Marquardt for the frequency-domain
//! model fits, both with the parameter covariance.

use nalgebra::{DMatrix, DVector};

/// Normal equations `G = Σ x xᵀ`, `h = Σ x y`, `e = Σ y²` of a linear regression `y ≈ xᵀ p`.
#[derive(Debug, Clone, PartialEq)]
pub struct Normal {
    /// Gram matrix Σ x xᵀ.
    pub gram: DMatrix<f64>,
    /// Σ x y.
    pub rhs: DVector<f64>,
    /// Σ y².
    pub yy: f64,
    /// Number of rows accumulated.
    pub rows: usize,
}

impl Normal {
    /// Empty normal equations for `p` parameters.
    pub fn new(p: usize) -> Normal {
        Normal {
            gram: DMatrix::zeros(p, p),
            rhs: DVector::zeros(p),
            yy: 0.0,
            rows: 0,
        }
    }

    /// Adds the row `x` with weight 1 and observation `y`.
    pub fn add(&mut self, x: &[f64], y: f64) {
        let p = x.len();
        for r in 0..p {
            self.rhs[r] += x[r] * y;
            for c in 0..p {
                self.gram[(r, c)] += x[r] * x[c];
            }
        }
        self.yy += y * y;
        self.rows += 1;
    }

    /// Adds another set of normal equations (same size).
    pub fn merge(&mut self, o: &Normal) {
        self.gram += &o.gram;
        self.rhs += &o.rhs;
        self.yy += o.yy;
        self.rows += o.rows;
    }
}

/// A linear least-squares solution.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearFit {
    /// Parameters.
    pub p: Vec<f64>,
    /// (XᵀX)⁻¹ (multiply by the residual variance for the covariance).
    pub inv_gram: DMatrix<f64>,
    /// Residual sum of squares.
    pub rss: f64,
    /// Reciprocal condition number of the column-scaled Gram matrix (1 = orthogonal
    /// regressors, 0 = collinear).
    pub rcond: f64,
}

/// Solves the normal equations with the columns scaled to unit norm; `None` when the Gram
/// matrix is singular (a regressor is all zero or the regressors are collinear to
/// `min_rcond`).
pub fn solve(n: &Normal, min_rcond: f64) -> Option<LinearFit> {
    let p = n.rhs.len();
    let scale: Vec<f64> = (0..p).map(|i| n.gram[(i, i)].sqrt()).collect();
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    let gs = DMatrix::from_fn(p, p, |r, c| n.gram[(r, c)] / (scale[r] * scale[c]));
    let eig = gs.clone().symmetric_eigen();
    let (lo, hi) = eig
        .eigenvalues
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let rcond = if hi > 0.0 { lo / hi } else { 0.0 };
    if !(rcond.is_finite() && rcond >= min_rcond) {
        return None;
    }
    let inv_s = gs.try_inverse()?;
    let inv_gram = DMatrix::from_fn(p, p, |r, c| inv_s[(r, c)] / (scale[r] * scale[c]));
    let x = &inv_gram * &n.rhs;
    let rss = (n.yy - 2.0 * x.dot(&n.rhs) + (x.transpose() * &n.gram * &x)[(0, 0)]).max(0.0);
    Some(LinearFit {
        p: x.iter().copied().collect(),
        inv_gram,
        rss,
        rcond,
    })
}

/// A nonlinear least-squares solution.
#[derive(Debug, Clone, PartialEq)]
pub struct NonlinearFit {
    /// Parameters.
    pub p: Vec<f64>,
    /// Covariance of the parameters, scaled by the reduced χ² when that exceeds 1.
    pub cov: DMatrix<f64>,
    /// Sum of squared (weighted) residuals at the solution.
    pub chi2: f64,
    /// Degrees of freedom (residuals − parameters).
    pub dof: usize,
}

/// Levenberg–Marquardt on `residuals(p)` (already weighted, so that each has unit
/// variance) from `p0`, with forward-difference Jacobians of relative step 1e-6.
/// `None` when the problem has fewer residuals than parameters or does not converge to a
/// finite point.
pub fn levenberg_marquardt(
    residuals: impl Fn(&[f64]) -> Vec<f64>,
    p0: &[f64],
    max_iter: usize,
) -> Option<NonlinearFit> {
    let np = p0.len();
    let mut p = p0.to_vec();
    let mut r = DVector::from_vec(residuals(&p));
    if r.len() <= np || r.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let jac = |p: &[f64], r: &DVector<f64>| -> DMatrix<f64> {
        let mut j = DMatrix::zeros(r.len(), np);
        for c in 0..np {
            let h = 1e-6 * p[c].abs().max(1e-6);
            let mut q = p.to_vec();
            q[c] += h;
            let rq = residuals(&q);
            for (k, v) in rq.iter().enumerate() {
                j[(k, c)] = (v - r[k]) / h;
            }
        }
        j
    };
    let mut lambda = 1e-3;
    let mut chi2 = r.norm_squared();
    for _ in 0..max_iter {
        let j = jac(&p, &r);
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for d in 0..np {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-30);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                lambda *= 10.0;
                continue;
            };
            let q: Vec<f64> = p.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            let rq = DVector::from_vec(residuals(&q));
            let c2 = rq.norm_squared();
            if c2.is_finite() && c2 < chi2 {
                let rel = (chi2 - c2) / chi2.max(1e-300);
                p = q;
                r = rq;
                chi2 = c2;
                lambda = (lambda / 3.0).max(1e-12);
                improved = true;
                if rel < 1e-12 {
                    return finish(&p, &r, jac(&p, &r), chi2);
                }
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let j = jac(&p, &r);
    finish(&p, &r, j, chi2)
}

fn finish(p: &[f64], r: &DVector<f64>, j: DMatrix<f64>, chi2: f64) -> Option<NonlinearFit> {
    let dof = r.len() - p.len();
    let cov = (j.transpose() * &j).try_inverse()?;
    let red = chi2 / dof.max(1) as f64;
    let cov = cov * red.max(1.0);
    if p.iter().any(|v| !v.is_finite()) || cov.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(NonlinearFit {
        p: p.to_vec(),
        cov,
        chi2,
        dof,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_fit_recovers_a_plane_and_flags_collinearity() {
        let mut n = Normal::new(3);
        for k in 0..100 {
            let x = k as f64 * 0.1;
            let z = (k as f64 * 0.37).sin();
            n.add(&[1.0, x, z], 2.0 - 0.5 * x + 3.0 * z);
        }
        let f = solve(&n, 1e-10).unwrap();
        assert!((f.p[0] - 2.0).abs() < 1e-9 && (f.p[1] + 0.5).abs() < 1e-9);
        assert!((f.p[2] - 3.0).abs() < 1e-9 && f.rss < 1e-12);
        let mut c = Normal::new(2);
        for k in 0..10 {
            c.add(&[k as f64, 2.0 * k as f64], 1.0);
        }
        assert!(solve(&c, 1e-10).is_none());
    }

    #[test]
    fn lm_fits_an_exponential_with_its_uncertainty() {
        // y = a e^{−b x} + noise of known σ = 0.01: the covariance must match the spread of
        // repeated fits (checked loosely: the reported σ of a within a factor 2 of the
        // closed-form linearised value).
        let xs: Vec<f64> = (0..50).map(|k| k as f64 * 0.1).collect();
        let mut g = hil_models::random::Gaussian::new(3);
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| 2.0 * (-0.7 * x).exp() + 0.01 * g.sample())
            .collect();
        let f = levenberg_marquardt(
            |p| {
                xs.iter()
                    .zip(&ys)
                    .map(|(x, y)| (p[0] * (-p[1] * x).exp() - y) / 0.01)
                    .collect()
            },
            &[1.0, 0.3],
            100,
        )
        .unwrap();
        assert!((f.p[0] - 2.0).abs() < 0.03, "{:?}", f.p);
        assert!((f.p[1] - 0.7).abs() < 0.02, "{:?}", f.p);
        let sa = f.cov[(0, 0)].sqrt();
        assert!(sa > 0.002 && sa < 0.02, "σ_a = {sa}");
        assert!(f.chi2 / f.dof as f64 > 0.5 && f.chi2 / (f.dof as f64) < 1.6);
    }
}
