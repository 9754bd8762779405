//! Optimal gated assignment (Hungarian / Kuhn–Munkres with potentials, O(n² m)).
//!
//! Input: a `rows × cols` cost matrix where `None` marks a pair outside its gate.
//! Output: the pairs of a maximum-cardinality matching among gated pairs that has the
//! least total cost among those. Both the tracker (distance in metres) and the camera
//! fusion (azimuth in radians) use it; the paper names greedy nearest matching as its
//! weakness, this replaces it.

/// A dense cost matrix with gated (infeasible) entries.
#[derive(Debug, Clone)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    costs: Vec<Option<f64>>,
}

impl CostMatrix {
    /// A matrix with every pair gated out.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols, costs: vec![None; rows * cols] }
    }

    /// Sets the cost of `(row, col)`; non-finite or negative costs stay gated out.
    pub fn set(&mut self, row: usize, col: usize, cost: f64) {
        if row < self.rows && col < self.cols && cost.is_finite() && cost >= 0.0 {
            self.costs[row * self.cols + col] = Some(cost);
        }
    }

    /// The cost of `(row, col)`; `None` when gated out or outside the matrix.
    pub fn get(&self, row: usize, col: usize) -> Option<f64> {
        if row < self.rows && col < self.cols { self.costs[row * self.cols + col] } else { None }
    }

    /// Rows of the matrix.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the matrix.
    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// Solves the gated assignment; returns `(row, col)` pairs sorted by row.
pub fn solve_assignment(matrix: &CostMatrix) -> Vec<(usize, usize)> {
    let (rows, cols) = (matrix.rows, matrix.cols);
    if rows == 0 || cols == 0 || matrix.costs.iter().all(Option::is_none) {
        return Vec::new();
    }
    // Gated pairs cost more than every feasible assignment together, so the optimum
    // first maximises the number of feasible pairs, then minimises their cost.
    let feasible_sum: f64 = matrix.costs.iter().flatten().sum();
    let big = 1.0 + 2.0 * feasible_sum;
    let transposed = rows > cols;
    let (n, m) = if transposed { (cols, rows) } else { (rows, cols) };
    let cost = |i: usize, j: usize| -> f64 {
        let (r, c) = if transposed { (j, i) } else { (i, j) };
        matrix.get(r, c).unwrap_or(big)
    };

    // 1-based potentials formulation; p[j] is the row matched to column j (0 = none).
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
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
            let mut j1 = 0usize;
            for j in 1..=m {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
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

    let mut pairs: Vec<(usize, usize)> = (1..=m)
        .filter(|&j| p[j] != 0)
        .map(|j| if transposed { (j - 1, p[j] - 1) } else { (p[j] - 1, j - 1) })
        .filter(|&(r, c)| matrix.get(r, c).is_some())
        .collect();
    pairs.sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn matrix(rows: &[&[Option<f64>]]) -> CostMatrix {
        let cols = rows.first().map_or(0, |r| r.len());
        let mut m = CostMatrix::new(rows.len(), cols);
        for (i, row) in rows.iter().enumerate() {
            for (j, c) in row.iter().enumerate() {
                if let Some(c) = c {
                    m.set(i, j, *c);
                }
            }
        }
        m
    }

    /// Greedy nearest-pair matching, the paper's baseline.
    fn greedy(m: &CostMatrix) -> Vec<(usize, usize)> {
        let mut cand: Vec<(f64, usize, usize)> =
            (0..m.rows()).flat_map(|i| (0..m.cols()).filter_map(move |j| m.get(i, j).map(|c| (c, i, j)))).collect();
        cand.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut ru, mut cu) = (vec![false; m.rows()], vec![false; m.cols()]);
        let mut out = Vec::new();
        for (_, i, j) in cand {
            if !ru[i] && !cu[j] {
                ru[i] = true;
                cu[j] = true;
                out.push((i, j));
            }
        }
        out.sort_unstable();
        out
    }

    #[test]
    fn optimal_assignment_beats_greedy_on_a_crossing() {
        // Two workers cross: tracks at x = 0 and x = 1, objects at 0.55 and 1.6, gate 1 m.
        let tracks = [0.0f64, 1.0];
        let objects = [0.55f64, 1.6];
        let mut m = CostMatrix::new(2, 2);
        for (i, t) in tracks.iter().enumerate() {
            for (j, o) in objects.iter().enumerate() {
                let d: f64 = (t - o).abs();
                if d <= 1.0 {
                    m.set(i, j, d);
                }
            }
        }
        // Greedy takes the closest pair (track 1, object 0) and strands the rest.
        assert_eq!(greedy(&m), vec![(1, 0)]);
        assert_eq!(solve_assignment(&m), vec![(0, 0), (1, 1)]);
    }

    #[test]
    fn rectangular_and_gated() {
        let m = matrix(&[&[Some(1.0), Some(2.0), None], &[None, Some(0.5), None]]);
        assert_eq!(solve_assignment(&m), vec![(0, 0), (1, 1)]);
        let tall = matrix(&[&[Some(3.0)], &[Some(1.0)], &[None]]);
        assert_eq!(solve_assignment(&tall), vec![(1, 0)]);
        assert!(solve_assignment(&CostMatrix::new(3, 0)).is_empty());
        assert!(solve_assignment(&CostMatrix::new(2, 2)).is_empty());
    }

    fn brute_force(m: &CostMatrix) -> (usize, f64) {
        // Best (count, -cost) over all injective maps rows -> cols ∪ {none}.
        fn rec(m: &CostMatrix, i: usize, used: &mut Vec<bool>, count: usize, cost: f64, best: &mut (usize, f64)) {
            if i == m.rows() {
                if count > best.0 || (count == best.0 && cost < best.1 - 1e-9) {
                    *best = (count, cost);
                }
                return;
            }
            rec(m, i + 1, used, count, cost, best);
            for j in 0..m.cols() {
                if !used[j]
                    && let Some(c) = m.get(i, j)
                {
                    used[j] = true;
                    rec(m, i + 1, used, count + 1, cost + c, best);
                    used[j] = false;
                }
            }
        }
        let mut best = (0, 0.0);
        rec(m, 0, &mut vec![false; m.cols()], 0, 0.0, &mut best);
        best
    }

    proptest! {
        #[test]
        fn matches_brute_force(rows in 0usize..5, cols in 0usize..5, seed in proptest::collection::vec(proptest::option::weighted(0.7, 0.0f64..10.0), 25)) {
            let mut m = CostMatrix::new(rows, cols);
            for i in 0..rows { for j in 0..cols { if let Some(c) = seed[i * 5 + j] { m.set(i, j, c); } } }
            let pairs = solve_assignment(&m);
            let cost: f64 = pairs.iter().map(|&(i, j)| m.get(i, j).unwrap_or(f64::NAN)).sum();
            let (best_count, best_cost) = brute_force(&m);
            prop_assert_eq!(pairs.len(), best_count);
            prop_assert!((cost - best_cost).abs() < 1e-6, "cost {} vs best {}", cost, best_cost);
        }
    }
}
