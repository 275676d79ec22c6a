//! Small dense linear algebra for the IK fast path: in-place Cholesky solves and an exact
//! active-set solver for box-constrained strictly convex QPs, on row-major `n × n` buffers
//! with no allocation.
//!
//! For the Panda's 7 × 7 normal equations these beat both nalgebra's and faer's general
//! factorisations (see `control/benches/ik.rs`, `dense_7x7_*`), which is why they exist.

/// Solves `H x = g` for symmetric positive definite `H` (row-major `n × n`, overwritten by
/// its Cholesky factor). Returns `false` (leaving `x` unspecified) when `H` is not positive
/// definite.
pub fn cholesky_solve(h: &mut [f64], n: usize, g: &[f64], x: &mut [f64]) -> bool {
    debug_assert!(h.len() >= n * n && g.len() >= n && x.len() >= n);
    for j in 0..n {
        let mut d = h[j * n + j];
        for k in 0..j {
            d -= h[j * n + k] * h[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        h[j * n + j] = d;
        for i in j + 1..n {
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= h[i * n + k] * h[j * n + k];
            }
            h[i * n + j] = s / d;
        }
    }
    // L y = g
    for i in 0..n {
        let mut s = g[i];
        for k in 0..i {
            s -= h[i * n + k] * x[k];
        }
        x[i] = s / h[i * n + i];
    }
    // Lᵀ x = y
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= h[k * n + i] * x[k];
        }
        x[i] = s / h[i * n + i];
    }
    true
}

/// Scratch space of [`box_qp`].
#[derive(Debug, Clone)]
pub struct BoxQpWork {
    n: usize,
    sub: Vec<f64>,
    rhs: Vec<f64>,
    sol: Vec<f64>,
    free: Vec<usize>,
    /// -1 at the lower bound, +1 at the upper, 0 free.
    state: Vec<i8>,
}

impl BoxQpWork {
    /// Scratch for problems of size `n`.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            sub: vec![0.0; n * n],
            rhs: vec![0.0; n],
            sol: vec![0.0; n],
            free: Vec::with_capacity(n),
            state: vec![0; n],
        }
    }
}

/// Minimises `½ xᵀ H x − gᵀ x` subject to `lo ≤ x ≤ hi` for symmetric positive definite `H`
/// (row-major `n × n`, left unchanged) by a primal–dual active-set method: solve on the free
/// set, clamp the variables that leave their box, free the bound ones whose multiplier has
/// the wrong sign; at most `4 n` rounds. Returns `true` when the KKT conditions hold on exit
/// (an optimum); `x` is always within the box.
pub fn box_qp(
    h: &[f64],
    g: &[f64],
    lo: &[f64],
    hi: &[f64],
    work: &mut BoxQpWork,
    x: &mut [f64],
) -> bool {
    let n = work.n;
    work.state.fill(0);
    for _ in 0..4 * n {
        // Solve for the free variables with the bound ones fixed.
        work.free.clear();
        for i in 0..n {
            match work.state[i] {
                -1 => x[i] = lo[i],
                1 => x[i] = hi[i],
                _ => work.free.push(i),
            }
        }
        let m = work.free.len();
        for (a, &i) in work.free.iter().enumerate() {
            let mut r = g[i];
            for j in 0..n {
                if work.state[j] != 0 {
                    r -= h[i * n + j] * x[j];
                }
            }
            work.rhs[a] = r;
            for (b, &j) in work.free.iter().enumerate() {
                work.sub[a * m + b] = h[i * n + j];
            }
        }
        if !cholesky_solve(&mut work.sub, m, &work.rhs, &mut work.sol) {
            for i in 0..n {
                x[i] = x[i].clamp(lo[i], hi[i]);
            }
            return false;
        }
        let mut changed = false;
        for (a, &i) in work.free.iter().enumerate() {
            let v = work.sol[a];
            if v < lo[i] {
                work.state[i] = -1;
                changed = true;
            } else if v > hi[i] {
                work.state[i] = 1;
                changed = true;
            }
            x[i] = v.clamp(lo[i], hi[i]);
        }
        if changed {
            continue;
        }
        // Multipliers of the bound variables: the gradient `H x − g` must push into the bound.
        let mut worst = 0.0;
        let mut release = None;
        for i in 0..n {
            if work.state[i] == 0 {
                continue;
            }
            let mut grad = -g[i];
            for j in 0..n {
                grad += h[i * n + j] * x[j];
            }
            // At the lower bound optimality needs grad ≥ 0; at the upper, grad ≤ 0.
            let violation = if work.state[i] < 0 { -grad } else { grad };
            if violation > worst {
                worst = violation;
                release = Some(i);
            }
        }
        match release {
            Some(i) if worst > 1e-12 => work.state[i] = 0,
            _ => return true,
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn spd(n: usize, vals: &[f64]) -> DMatrix<f64> {
        let a = DMatrix::from_row_slice(n, n, &vals[..n * n]);
        &a * a.transpose() + DMatrix::identity(n, n) * 0.1
    }

    proptest! {
        #![proptest_config(Config { cases: 300, rng_seed: RngSeed::Fixed(7), failure_persistence: None, ..Config::default() })]

        #[test]
        fn cholesky_matches_nalgebra(vals in prop::collection::vec(-1.0..1.0f64, 56)) {
            let n = 7;
            let h = spd(n, &vals);
            let g = DVector::from_row_slice(&vals[49..56]);
            let expected = h.clone().cholesky().unwrap().solve(&g);
            let mut buf: Vec<f64> = h.transpose().iter().copied().collect();
            let mut x = vec![0.0; n];
            prop_assert!(cholesky_solve(&mut buf, n, g.as_slice(), &mut x));
            for i in 0..n {
                prop_assert!((x[i] - expected[i]).abs() < 1e-9);
            }
        }

        /// The active-set answer satisfies the KKT conditions and is no worse than any of many
        /// random feasible points.
        #[test]
        fn box_qp_is_optimal(vals in prop::collection::vec(-1.0..1.0f64, 56), width in 0.01..1.0f64,
                             probes in prop::collection::vec(prop::collection::vec(0.0..1.0f64, 7), 50)) {
            let n = 7;
            let h = spd(n, &vals);
            let g: Vec<f64> = vals[49..56].iter().map(|v| v * 3.0).collect();
            let lo = vec![-width; n];
            let hi: Vec<f64> = (0..n).map(|i| width * (0.5 + i as f64 / 7.0)).collect();
            let hbuf: Vec<f64> = h.transpose().iter().copied().collect();
            let mut work = BoxQpWork::new(n);
            let mut x = vec![0.0; n];
            prop_assert!(box_qp(&hbuf, &g, &lo, &hi, &mut work, &mut x));
            let f = |x: &[f64]| {
                let xv = DVector::from_row_slice(x);
                0.5 * (xv.transpose() * &h * &xv)[0] - DVector::from_row_slice(&g).dot(&xv)
            };
            let best = f(&x);
            for i in 0..n {
                prop_assert!(x[i] >= lo[i] && x[i] <= hi[i]);
            }
            for p in probes {
                let y: Vec<f64> = (0..n).map(|i| lo[i] + p[i] * (hi[i] - lo[i])).collect();
                prop_assert!(f(&y) >= best - 1e-9);
            }
        }
    }

    #[test]
    fn indefinite_matrix_is_refused() {
        let mut h = vec![1.0, 2.0, 2.0, 1.0];
        let mut x = vec![0.0; 2];
        assert!(!cholesky_solve(&mut h, 2, &[1.0, 1.0], &mut x));
    }
}
