//! Minimum-cost assignment (the Hungarian method, Kuhn 1955 / Munkres 1957, in the O(n²m)
//! shortest-augmenting-path form with row and column potentials).
//!
//! In: a rows × cols cost matrix (rows ≤ cols after an internal transpose) with `f64::INFINITY`
//! for forbidden pairs. Out: for each row, the column it is assigned to, or None when only
//! forbidden pairs were left for it. Used to match first-frame labels to reconstructed markers
//! and, in the marker inventory, identities to observations.

/// Assign each row a distinct column minimising the total cost; forbidden (infinite) pairs are never
/// returned. `cost[r * cols + c]`.
pub fn assign(rows: usize, cols: usize, cost: &[f64]) -> Vec<Option<usize>> {
    assert_eq!(cost.len(), rows * cols, "cost matrix size");
    if rows == 0 || cols == 0 {
        return vec![None; rows];
    }
    if rows > cols {
        let transposed: Vec<f64> = (0..cols * rows).map(|i| cost[(i % rows) * cols + i / rows]).collect();
        let by_col = assign(cols, rows, &transposed);
        let mut out = vec![None; rows];
        for (c, r) in by_col.into_iter().enumerate() {
            if let Some(r) = r {
                out[r] = Some(c);
            }
        }
        return out;
    }
    // Forbidden pairs get a finite cost larger than any feasible total, then are filtered out.
    let finite_max = cost.iter().filter(|c| c.is_finite()).fold(0.0f64, |a, &c| a.max(c.abs()));
    let big = (finite_max + 1.0) * (rows as f64 + 1.0) * 4.0;
    let at = |r: usize, c: usize| {
        let v = cost[r * cols + c];
        if v.is_finite() {
            v
        } else {
            big
        }
    };
    // 1-based arrays per the classical formulation; index 0 is the virtual column.
    let (n, m) = (rows, cols);
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if !used[j] {
                    let cur = at(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 && cost[(p[j] - 1) * cols + (j - 1)].is_finite() {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn brute(rows: usize, cols: usize, cost: &[f64]) -> f64 {
        fn go(r: usize, rows: usize, cols: usize, cost: &[f64], used: &mut Vec<bool>) -> f64 {
            if r == rows {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[r * cols + c] + go(r + 1, rows, cols, cost, used));
                    used[c] = false;
                }
            }
            best
        }
        go(0, rows, cols, cost, &mut vec![false; cols])
    }

    #[test]
    fn optimal_on_random_matrices() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let rows = rng.random_range(1..6);
            let cols = rng.random_range(rows..7);
            let cost: Vec<f64> = (0..rows * cols).map(|_| rng.random_range(0.0..100.0)).collect();
            let a = assign(rows, cols, &cost);
            let total: f64 = a.iter().enumerate().map(|(r, c)| cost[r * cols + c.unwrap()]).sum();
            assert!((total - brute(rows, cols, &cost)).abs() < 1e-9);
            let mut cs: Vec<usize> = a.iter().map(|c| c.unwrap()).collect();
            cs.sort();
            cs.dedup();
            assert_eq!(cs.len(), rows);
        }
    }

    #[test]
    fn forbidden_pairs_and_more_rows_than_columns() {
        let inf = f64::INFINITY;
        // 3 rows, 2 columns; row 2 can only take column 0, which row 0 prefers slightly.
        let cost = [1.0, 2.0, inf, 1.0, 1.5, inf];
        let a = assign(3, 2, &cost);
        assert_eq!(a.iter().filter(|x| x.is_some()).count(), 2);
        assert_eq!(a[1], Some(1));
        let only_forbidden = assign(1, 2, &[inf, inf]);
        assert_eq!(only_forbidden, vec![None]);
    }
}
