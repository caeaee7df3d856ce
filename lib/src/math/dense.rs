//! Small dense linear systems, solved in place without allocation.

use nalgebra::DMatrix;

/// Solves A x = b by Gaussian elimination with partial pivoting, overwriting A and leaving x
/// in b; no allocation. Fails on a zero or non-finite pivot (A singular, or a non-finite
/// state).
pub(crate) fn solve_in_place(a: &mut DMatrix<f64>, b: &mut [f64]) -> Result<(), ()> {
    let n = b.len();
    for k in 0..n {
        let p = (k..n)
            .max_by(|&i, &j| a[(i, k)].abs().total_cmp(&a[(j, k)].abs()))
            .expect("k < n");
        if a[(p, k)] == 0.0 || !a[(p, k)].is_finite() {
            return Err(());
        }
        if p != k {
            a.swap_rows(p, k);
            b.swap(p, k);
        }
        for i in k + 1..n {
            let factor = a[(i, k)] / a[(k, k)];
            for j in k..n {
                a[(i, j)] -= factor * a[(k, j)];
            }
            b[i] -= factor * b[k];
        }
    }
    for k in (0..n).rev() {
        let mut x = b[k];
        for j in k + 1..n {
            x -= a[(k, j)] * b[j];
        }
        b[k] = x / a[(k, k)];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_system_that_needs_pivoting() {
        // a[0][0] = 0 forces a row swap.
        let a0 = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 4.0]);
        let x = [1.0, -2.0, 0.5];
        let mut b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a0[(i, j)] * x[j]).sum())
            .collect();
        let mut a = a0.clone();
        solve_in_place(&mut a, &mut b).unwrap();
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14, "{b:?}");
        }
    }

    #[test]
    fn fails_on_a_singular_or_non_finite_matrix() {
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        assert!(solve_in_place(&mut a, &mut [1.0, 1.0]).is_err());
        let mut a = DMatrix::from_row_slice(2, 2, &[f64::NAN, 0.0, 0.0, 1.0]);
        assert!(solve_in_place(&mut a, &mut [1.0, 1.0]).is_err());
    }
}
