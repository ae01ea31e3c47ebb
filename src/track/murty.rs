//! Optimal and k-best assignment.
//!
//! * [`hungarian`] — minimum-cost assignment of every row of an `n × m` cost matrix
//!   (`n ≤ m`) to a distinct column, by shortest augmenting paths with potentials
//!   (Kuhn–Munkres in the Jonker–Volgenant form), `O(n² m)`. Forbidden pairs are
//!   `f64::INFINITY`.
//! * [`murty`] — Murty's (1968) k best assignments, ranked by cost, by partitioning the
//!   solution space: each popped solution spawns one sub-problem per row, with that row's
//!   assignment forbidden and the rows before it forced. `O(k · n · n² m)`.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Row-major dense cost matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Entries, row-major (`rows × cols`); `+∞` marks a forbidden pair.
    pub data: Vec<f64>,
}

impl CostMatrix {
    /// All entries forbidden (`+∞`).
    pub fn forbidden(rows: usize, cols: usize) -> Self {
        CostMatrix {
            rows,
            cols,
            data: vec![f64::INFINITY; rows * cols],
        }
    }

    /// From a slice of rows of equal length. Panics on a ragged matrix.
    pub fn from_rows(rows: &[Vec<f64>]) -> Self {
        let cols = rows.first().map_or(0, |r| r.len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            assert_eq!(r.len(), cols, "ragged cost matrix");
            data.extend_from_slice(r);
        }
        CostMatrix {
            rows: rows.len(),
            cols,
            data,
        }
    }

    /// Cost of row `i`, column `j`.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }

    /// Sets the cost of row `i`, column `j`.
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }

    /// Cost of an assignment (row → column).
    pub fn cost(&self, assignment: &[usize]) -> f64 {
        assignment
            .iter()
            .enumerate()
            .map(|(i, &j)| self.get(i, j))
            .sum()
    }
}

/// Minimum-cost assignment: `Some((cost, col_of_row))`, `None` if infeasible (some row
/// cannot be given a distinct finite-cost column) or `rows > cols`.
pub fn hungarian(c: &CostMatrix) -> Option<(f64, Vec<usize>)> {
    let (n, m) = (c.rows, c.cols);
    if n == 0 {
        return Some((0.0, Vec::new()));
    }
    if n > m {
        return None;
    }
    const INF: f64 = f64::INFINITY;
    // 1-based potentials as in the classic formulation; p[j] = row (1-based) of column j.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    let mut minv = vec![INF; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        minv.iter_mut().for_each(|x| *x = INF);
        used.iter_mut().for_each(|x| *x = false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = INF;
            let mut j1 = 0usize;
            let row = &c.data[(i0 - 1) * m..i0 * m];
            for j in 1..=m {
                if !used[j] {
                    let cur = row[j - 1] - u[i0] - v[j];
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
            if !delta.is_finite() {
                return None;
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
    let mut a = vec![usize::MAX; n];
    for j in 1..=m {
        if p[j] != 0 {
            a[p[j] - 1] = j - 1;
        }
    }
    let cost = c.cost(&a);
    if !cost.is_finite() {
        return None;
    }
    Some((cost, a))
}

struct Node {
    cost: f64,
    assignment: Vec<usize>,
    matrix: CostMatrix,
    /// Rows `0..first_free` are forced in `matrix` (only later rows branch).
    first_free: usize,
}

impl PartialEq for Node {
    fn eq(&self, o: &Self) -> bool {
        self.cost == o.cost
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Node {
    // min-heap on cost
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost.total_cmp(&self.cost)
    }
}

/// The `k` lowest-cost assignments, ascending by cost (fewer if fewer exist).
pub fn murty(c: &CostMatrix, k: usize) -> Vec<(f64, Vec<usize>)> {
    let mut out = Vec::with_capacity(k);
    if k == 0 {
        return out;
    }
    let Some((cost, assignment)) = hungarian(c) else {
        return out;
    };
    let mut heap = BinaryHeap::new();
    heap.push(Node {
        cost,
        assignment,
        matrix: c.clone(),
        first_free: 0,
    });
    while let Some(node) = heap.pop() {
        out.push((node.cost, node.assignment.clone()));
        if out.len() == k {
            break;
        }
        let n = node.matrix.rows;
        let mut work = node.matrix;
        for i in node.first_free..n {
            let ai = node.assignment[i];
            // child: forbid (i, a_i), rows < i forced (already in `work`)
            let mut child = work.clone();
            child.set(i, ai, f64::INFINITY);
            if let Some((cc, ca)) = hungarian(&child) {
                heap.push(Node {
                    cost: cc,
                    assignment: ca,
                    matrix: child,
                    first_free: i,
                });
            }
            // force (i, a_i) for the next children
            for j in 0..work.cols {
                if j != ai {
                    work.set(i, j, f64::INFINITY);
                }
            }
            for r in 0..n {
                if r != i {
                    work.set(r, ai, f64::INFINITY);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn brute(c: &CostMatrix) -> Vec<f64> {
        fn rec(c: &CostMatrix, i: usize, used: &mut Vec<bool>, acc: f64, out: &mut Vec<f64>) {
            if i == c.rows {
                if acc.is_finite() {
                    out.push(acc);
                }
                return;
            }
            for j in 0..c.cols {
                if !used[j] && c.get(i, j).is_finite() {
                    used[j] = true;
                    rec(c, i + 1, used, acc + c.get(i, j), out);
                    used[j] = false;
                }
            }
        }
        let mut out = Vec::new();
        rec(c, 0, &mut vec![false; c.cols], 0.0, &mut out);
        out.sort_by(f64::total_cmp);
        out
    }

    #[test]
    fn hungarian_small_known() {
        let c = CostMatrix::from_rows(&[
            vec![4.0, 1.0, 3.0],
            vec![2.0, 0.0, 5.0],
            vec![3.0, 2.0, 2.0],
        ]);
        let (cost, a) = hungarian(&c).unwrap();
        assert_eq!(cost, 5.0);
        assert_eq!(a, vec![1, 0, 2]);
        let inf = f64::INFINITY;
        let c = CostMatrix::from_rows(&[vec![1.0, inf], vec![2.0, inf]]);
        assert!(hungarian(&c).is_none());
    }

    #[test]
    fn murty_matches_brute_force_on_random_matrices() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        for trial in 0..300 {
            let n = rng.gen_range(1..=4);
            let m = rng.gen_range(n..=6);
            let mut c = CostMatrix::forbidden(n, m);
            for i in 0..n {
                for j in 0..m {
                    if rng.gen_bool(0.8) {
                        c.set(i, j, rng.gen_range(-5.0..5.0));
                    }
                }
            }
            let all = brute(&c);
            let k = rng.gen_range(1..=12);
            let got = murty(&c, k);
            assert_eq!(got.len(), all.len().min(k), "trial {trial}");
            for (r, (cost, a)) in got.iter().enumerate() {
                assert!(
                    (cost - all[r]).abs() < 1e-9,
                    "trial {trial} rank {r}: {cost} vs {}",
                    all[r]
                );
                assert!((c.cost(a) - cost).abs() < 1e-9);
                let mut cols = a.clone();
                cols.sort();
                cols.dedup();
                assert_eq!(cols.len(), n, "columns distinct");
            }
            // distinct assignments
            for x in 0..got.len() {
                for y in (x + 1)..got.len() {
                    assert_ne!(got[x].1, got[y].1);
                }
            }
        }
    }
}
