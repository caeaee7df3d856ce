//! Banded Cholesky factorisation, for the ANCF tethers' constant mass matrices.

/// Cholesky factorisation of a symmetric positive-definite band matrix (lower band of
/// half-width p), stored row by row: `l[i*(p+1) + (i-j)]` holds L(i, j) for i − p ≤ j ≤ i.
#[derive(Debug, Clone)]
pub(crate) struct BandedCholesky {
    n: usize,
    p: usize,
    l: Vec<f64>,
}

impl BandedCholesky {
    pub(crate) fn zeros(n: usize, p: usize) -> BandedCholesky {
        BandedCholesky {
            n,
            p,
            l: vec![0.0; n * (p + 1)],
        }
    }
    pub(crate) fn add(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j <= i && i - j <= self.p);
        self.l[i * (self.p + 1) + (i - j)] += v;
    }
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        self.l[i * (self.p + 1) + (i - j)]
    }
    pub(crate) fn factor(&mut self) -> Result<(), String> {
        let p = self.p;
        for i in 0..self.n {
            for j in i.saturating_sub(p)..=i {
                let mut s = self.get(i, j);
                for k in i.saturating_sub(p).max(j.saturating_sub(p))..j {
                    s -= self.get(i, k) * self.get(j, k);
                }
                let idx = i * (p + 1) + (i - j);
                if i == j {
                    if s <= 0.0 {
                        return Err(format!("not positive definite at row {i}"));
                    }
                    self.l[idx] = s.sqrt();
                } else {
                    self.l[idx] = s / self.get(j, j);
                }
            }
        }
        Ok(())
    }
    /// Solves L Lᵀ y = x in place on the entries x[index(i)].
    pub(crate) fn solve_strided(&self, x: &mut [f64], index: impl Fn(usize) -> usize) {
        let p = self.p;
        for i in 0..self.n {
            let mut s = x[index(i)];
            for k in i.saturating_sub(p)..i {
                s -= self.get(i, k) * x[index(k)];
            }
            x[index(i)] = s / self.get(i, i);
        }
        for i in (0..self.n).rev() {
            let mut s = x[index(i)];
            for k in (i + 1)..(i + 1 + p).min(self.n) {
                s -= self.get(k, i) * x[index(k)];
            }
            x[index(i)] = s / self.get(i, i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A symmetric positive-definite matrix of half-bandwidth 2 (diagonally dominant).
    fn band_matrix(n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => 6.0 + i as f64,
            1 => -1.5,
            2 => 0.5,
            _ => 0.0,
        })
    }

    #[test]
    fn solves_as_the_dense_cholesky() {
        let n = 7;
        let a = band_matrix(n);
        let mut band = BandedCholesky::zeros(n, 2);
        for i in 0..n {
            for j in i.saturating_sub(2)..=i {
                band.add(i, j, a[(i, j)]);
            }
        }
        band.factor().unwrap();
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let dense = a
            .clone()
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_column_slice(&rhs));
        // Strided: the unknowns sit at the odd entries of a longer vector.
        let mut x = vec![0.0; 2 * n + 1];
        for i in 0..n {
            x[2 * i + 1] = rhs[i];
        }
        band.solve_strided(&mut x, |i| 2 * i + 1);
        for i in 0..n {
            assert!(
                (x[2 * i + 1] - dense[i]).abs() < 1e-14,
                "{i}: {} vs {}",
                x[2 * i + 1],
                dense[i]
            );
            assert_eq!(x[2 * i], 0.0);
        }
    }

    #[test]
    fn rejects_a_matrix_that_is_not_positive_definite() {
        let mut band = BandedCholesky::zeros(2, 1);
        band.add(0, 0, 1.0);
        band.add(1, 0, 2.0);
        band.add(1, 1, 1.0);
        assert!(band.factor().unwrap_err().contains("row 1"));
    }
}
