//! Sparse symmetric positive-definite systems of 3 × 3 blocks, solved by block Cholesky
//! factorisation in minimum-degree order (Tinney & Walker, Proc. IEEE 1967; George & Liu,
//! "Computer Solution of Large Sparse Positive Definite Systems", 1981, ch. 5): eliminating
//! first the unknowns with the fewest neighbours keeps the factor of a pose graph's reduced
//! system near the graph's own sparsity, where a dense factorisation costs the cube of the
//! number of submaps, and a drive that keeps revisiting a building slows without end.

// Index loops below mirror the matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

use std::collections::{BTreeMap, BTreeSet};

/// A 3 × 3 block, `[row][column]`.
pub type M3 = [[f64; 3]; 3];

/// A symmetric matrix of 3 × 3 blocks: row `i` maps each column `j` with a block to block
/// (i, j). Both (i, j) and (j, i) are stored, each the other's transpose.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BlockMatrix {
    rows: Vec<BTreeMap<usize, M3>>,
}

impl BlockMatrix {
    /// An `n × n`-block matrix of zeros.
    pub fn new(n: usize) -> Self {
        BlockMatrix {
            rows: vec![BTreeMap::new(); n],
        }
    }

    /// Blocks per side.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Adds `scale · block` to block (i, j) alone (the caller keeps the matrix symmetric).
    pub fn add(&mut self, i: usize, j: usize, block: &M3, scale: f64) {
        let entry = self.rows[i].entry(j).or_insert([[0.0; 3]; 3]);
        for a in 0..3 {
            for b in 0..3 {
                entry[a][b] += scale * block[a][b];
            }
        }
    }

    /// Block (i, j), zero where absent.
    pub fn get(&self, i: usize, j: usize) -> M3 {
        self.rows[i].get(&j).copied().unwrap_or([[0.0; 3]; 3])
    }

    /// An elimination order of the blocks by minimum degree: each step eliminates the block
    /// with the fewest uneliminated neighbours (the lowest index of a tie), joining its
    /// neighbours to each other as the factorisation will.
    pub fn min_degree_order(&self) -> Vec<usize> {
        let n = self.rows.len();
        let mut adjacent: Vec<BTreeSet<usize>> = self
            .rows
            .iter()
            .enumerate()
            .map(|(i, row)| row.keys().copied().filter(|&j| j != i).collect())
            .collect();
        let mut eliminated = vec![false; n];
        let mut order = Vec::with_capacity(n);
        for _ in 0..n {
            let Some(v) = (0..n)
                .filter(|&i| !eliminated[i])
                .min_by_key(|&i| (adjacent[i].len(), i))
            else {
                break;
            };
            eliminated[v] = true;
            order.push(v);
            let neighbours: Vec<usize> = std::mem::take(&mut adjacent[v]).into_iter().collect();
            for &u in &neighbours {
                adjacent[u].remove(&v);
                adjacent[u].extend(neighbours.iter().copied().filter(|&w| w != u));
            }
        }
        order
    }

    /// The factor's structure for elimination in `order`: which blocks each elimination
    /// reads and updates. It depends on the matrix's pattern alone, so one serves every
    /// matrix of that pattern ([`Symbolic::fits`]), as the iterations of one optimisation.
    pub fn symbolic(&self, order: &[usize]) -> Symbolic {
        let n = self.rows.len();
        // Each row's blocks as elimination will have filled them in.
        let mut pattern: Vec<BTreeSet<usize>> = self
            .rows
            .iter()
            .map(|row| row.keys().copied().collect())
            .collect();
        let mut eliminated = vec![false; n];
        let mut columns = Vec::with_capacity(order.len());
        for &v in order {
            if v >= n || eliminated[v] {
                break;
            }
            eliminated[v] = true;
            let column: Vec<usize> = pattern[v]
                .iter()
                .copied()
                .filter(|&u| !eliminated[u])
                .collect();
            for &u in &column {
                pattern[u].extend(column.iter().copied());
            }
            columns.push((v, column));
        }
        let keys: Vec<Vec<usize>> = pattern
            .into_iter()
            .map(|p| p.into_iter().collect())
            .collect();
        let mut start = Vec::with_capacity(n + 1);
        start.push(0);
        for row in &keys {
            start.push(start.last().copied().unwrap_or(0) + row.len());
        }
        let slot = |i: usize, j: usize| -> Option<u32> {
            keys[i]
                .binary_search(&j)
                .ok()
                .map(|p| (start[i] + p) as u32)
        };
        let mut steps = Vec::with_capacity(columns.len());
        let (mut below, mut updates) = (Vec::new(), Vec::new());
        for (v, column) in columns {
            let below_start = below.len();
            for &u in &column {
                below.push((u, slot(u, v)));
            }
            for &u in &column {
                for &w in &column {
                    updates.push(slot(u, w).expect("filled in above"));
                }
            }
            steps.push(Step {
                block: v,
                diagonal: slot(v, v),
                below: below_start..below.len(),
            });
        }
        Symbolic {
            complete: steps.len() == n && order.len() == n,
            keys,
            start,
            steps,
            below,
            updates,
        }
    }
}

/// One elimination of [`Symbolic`]: block `block`, its diagonal's slot, and its column below
/// the diagonal (the uneliminated blocks it touches, ascending) as a range of `below`.
#[derive(Debug, Clone)]
struct Step {
    block: usize,
    diagonal: Option<u32>,
    below: std::ops::Range<usize>,
}

/// The structure of a block Cholesky factorisation ([`BlockMatrix::symbolic`]): the filled-in
/// pattern of every row, and per elimination the blocks it reads and the slots it updates,
/// in the order the factorisation visits them.
#[derive(Debug, Clone)]
pub struct Symbolic {
    /// The order was a permutation of every block.
    complete: bool,
    /// Row i's columns, ascending; its blocks are slots `start[i]..start[i + 1]`.
    keys: Vec<Vec<usize>>,
    start: Vec<usize>,
    steps: Vec<Step>,
    /// Per step, each block u below the diagonal with the slot of (u, v) (`None`: zero).
    below: Vec<(usize, Option<u32>)>,
    /// Per step, the slot of (u, w) for every u, w of its column, row-major.
    updates: Vec<u32>,
}

impl Symbolic {
    /// Block updates a factorisation makes (3 × 3 products): its work.
    pub fn updates(&self) -> usize {
        self.updates.len()
    }

    /// Whether `m` has this structure's size and only blocks inside its pattern.
    pub fn fits(&self, m: &BlockMatrix) -> bool {
        m.rows.len() == self.keys.len()
            && m.rows
                .iter()
                .zip(&self.keys)
                .all(|(row, keys)| row.keys().all(|j| keys.binary_search(j).is_ok()))
    }

    /// Solves `m · x = b` with this structure; `None` if `m` does not
    /// [`fit`](Self::fits) it or is not positive definite. The arithmetic is that of
    /// eliminating the blocks in place, one after another, in the structure's order.
    pub fn solve(&self, m: &BlockMatrix, b: &[[f64; 3]]) -> Option<Vec<[f64; 3]>> {
        if !self.complete || m.rows.len() != self.keys.len() || b.len() != m.rows.len() {
            return None;
        }
        let mut values = vec![[[0.0; 3]; 3]; self.start.last().copied().unwrap_or(0)];
        for (i, row) in m.rows.iter().enumerate() {
            for (j, block) in row {
                // A block outside the pattern: `m` does not fit.
                let p = self.keys[i].binary_search(j).ok()?;
                values[self.start[i] + p] = *block;
            }
        }
        let mut diagonal = vec![[[0.0; 3]; 3]; self.keys.len()];
        let mut factor = vec![[[0.0; 3]; 3]; self.below.len()];
        let mut updates = self.updates.iter();
        for step in &self.steps {
            let l = cholesky3(&values[step.diagonal? as usize])?;
            for (f, &(_, s)) in factor[step.below.clone()]
                .iter_mut()
                .zip(&self.below[step.below.clone()])
            {
                let a_uv = s.map_or([[0.0; 3]; 3], |s| values[s as usize]);
                *f = a_uv.map(|row| forward(&l, row));
            }
            let column = &factor[step.below.clone()];
            for l_uv in column {
                for l_wv in column {
                    let slot = *updates.next()? as usize;
                    let entry = &mut values[slot];
                    for r in 0..3 {
                        for c in 0..3 {
                            entry[r][c] -= (0..3).map(|k| l_uv[r][k] * l_wv[c][k]).sum::<f64>();
                        }
                    }
                }
            }
            diagonal[step.block] = l;
        }
        let mut y = b.to_vec();
        for step in &self.steps {
            let v = step.block;
            y[v] = forward(&diagonal[v], y[v]);
            for (&(u, _), l_uv) in self.below[step.below.clone()]
                .iter()
                .zip(&factor[step.below.clone()])
            {
                for r in 0..3 {
                    y[u][r] -= (0..3).map(|k| l_uv[r][k] * y[v][k]).sum::<f64>();
                }
            }
        }
        for step in self.steps.iter().rev() {
            let v = step.block;
            let mut rhs = y[v];
            for (&(u, _), l_uv) in self.below[step.below.clone()]
                .iter()
                .zip(&factor[step.below.clone()])
            {
                for k in 0..3 {
                    rhs[k] -= (0..3).map(|r| l_uv[r][k] * y[u][r]).sum::<f64>();
                }
            }
            y[v] = backward(&diagonal[v], rhs);
        }
        Some(y)
    }
}

/// The lower-triangular L with L Lᵀ = `m`, or `None` if `m` is not positive definite.
fn cholesky3(m: &M3) -> Option<M3> {
    let mut l = [[0.0; 3]; 3];
    for j in 0..3 {
        let d = m[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..3 {
            l[i][j] = (m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    Some(l)
}

/// x with L x = y (L lower-triangular).
fn forward(l: &M3, y: [f64; 3]) -> [f64; 3] {
    let mut x = [0.0; 3];
    for i in 0..3 {
        x[i] = (y[i] - (0..i).map(|k| l[i][k] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}

/// x with Lᵀ x = y (L lower-triangular).
fn backward(l: &M3, y: [f64; 3]) -> [f64; 3] {
    let mut x = [0.0; 3];
    for i in (0..3).rev() {
        x[i] = (y[i] - (i + 1..3).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric positive-definite block matrix: a ring of `n` blocks (each joined to the
    /// next, the last to the first: fill-in on elimination) plus chords, diagonally dominant.
    fn ring(n: usize, chords: &[(usize, usize)]) -> BlockMatrix {
        let mut m = BlockMatrix::new(n);
        let mut edges: Vec<(usize, usize)> = (0..n).map(|i| (i, (i + 1) % n)).collect();
        edges.extend_from_slice(chords);
        for (e, &(i, j)) in edges.iter().enumerate() {
            let off: M3 = std::array::from_fn(|r| {
                std::array::from_fn(|c| 0.1 * ((e + 3 * r + c) % 5) as f64 - 0.2)
            });
            let off_t: M3 = std::array::from_fn(|r| std::array::from_fn(|c| off[c][r]));
            m.add(i, j, &off, 1.0);
            m.add(j, i, &off_t, 1.0);
        }
        for i in 0..n {
            let d: M3 = std::array::from_fn(|r| {
                std::array::from_fn(|c| if r == c { 10.0 + i as f64 } else { 0.5 })
            });
            m.add(i, i, &d, 1.0);
        }
        m
    }

    fn times(m: &BlockMatrix, x: &[[f64; 3]]) -> Vec<[f64; 3]> {
        (0..m.len())
            .map(|i| {
                let mut out = [0.0; 3];
                for (j, block) in (0..m.len()).map(|j| (j, m.get(i, j))) {
                    for r in 0..3 {
                        out[r] += (0..3).map(|c| block[r][c] * x[j][c]).sum::<f64>();
                    }
                }
                out
            })
            .collect()
    }

    #[test]
    fn a_sparse_system_with_fill_in_is_solved_in_any_elimination_order() {
        let m = ring(12, &[(0, 6), (3, 9), (2, 7)]);
        let b: Vec<[f64; 3]> = (0..12)
            .map(|i| [i as f64, 1.0 - i as f64, 0.5 * i as f64])
            .collect();
        let natural: Vec<usize> = (0..12).collect();
        let reversed: Vec<usize> = (0..12).rev().collect();
        let min_degree = m.min_degree_order();
        let mut sorted = min_degree.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, natural, "a permutation");
        for order in [&natural, &reversed, &min_degree] {
            let x = m.symbolic(order).solve(&m, &b).expect("positive definite");
            for (got, want) in times(&m, &x).iter().zip(&b) {
                for k in 0..3 {
                    assert!(
                        (got[k] - want[k]).abs() < 1e-10,
                        "{order:?}: {got:?} {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn minimum_degree_eliminates_a_chains_end_first_and_a_star_s_centre_late() {
        let mut chain = BlockMatrix::new(5);
        let mut star = BlockMatrix::new(5);
        let id: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for i in 0..5 {
            chain.add(i, i, &id, 1.0);
            star.add(i, i, &id, 1.0);
        }
        for i in 0..4 {
            chain.add(i, i + 1, &id, 0.1);
            chain.add(i + 1, i, &id, 0.1);
            star.add(2, if i < 2 { i } else { i + 1 }, &id, 0.1);
            star.add(if i < 2 { i } else { i + 1 }, 2, &id, 0.1);
        }
        assert_eq!(chain.min_degree_order()[0], 0);
        // The centre waits until all but one of its leaves are gone.
        let star_order = star.min_degree_order();
        assert!(
            star_order.iter().position(|&v| v == 2) >= Some(3),
            "{star_order:?}"
        );
    }

    #[test]
    fn one_structure_solves_every_matrix_of_its_pattern_and_refuses_others() {
        let m = ring(12, &[(0, 6), (3, 9), (2, 7)]);
        let order = m.min_degree_order();
        let structure = m.symbolic(&order);
        // The same pattern, other values: as that matrix's own structure solves it, to the bit.
        let mut other = m.clone();
        for i in 0..12 {
            let d: M3 = std::array::from_fn(|r| std::array::from_fn(|c| (r + c + i) as f64 * 0.1));
            let dt: M3 = std::array::from_fn(|r| std::array::from_fn(|c| d[c][r]));
            other.add(i, i, &d, 1.0);
            other.add(i, i, &dt, 1.0);
        }
        let b: Vec<[f64; 3]> = (0..12).map(|i| [1.0, i as f64, -2.0]).collect();
        assert!(structure.fits(&other));
        let shared = structure.solve(&other, &b).expect("positive definite");
        assert_eq!(
            Some(shared.clone()),
            other.symbolic(&order).solve(&other, &b)
        );
        for (got, want) in times(&other, &shared).iter().zip(&b) {
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 1e-10, "{got:?} {want:?}");
            }
        }
        // A block outside the pattern (a chord the ring's elimination never fills in).
        let mut wider = m.clone();
        let id: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let filled = |i: usize, j: usize| structure.keys[i].binary_search(&j).is_ok();
        let (i, j) = (0..12)
            .flat_map(|i| (0..12).map(move |j| (i, j)))
            .find(|&(i, j)| !filled(i, j))
            .expect("a block the factor leaves empty");
        wider.add(i, j, &id, 0.01);
        wider.add(j, i, &id, 0.01);
        assert!(!structure.fits(&wider));
        assert!(structure.solve(&wider, &b).is_none());
        // Another size, or an order that is not a permutation.
        assert!(!structure.fits(&BlockMatrix::new(11)));
        assert!(m.symbolic(&order[..11]).solve(&m, &b).is_none());
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_has_no_solution() {
        let mut m = BlockMatrix::new(2);
        let id: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        m.add(0, 0, &id, 1.0);
        m.add(1, 1, &id, 1.0);
        m.add(0, 1, &id, 2.0);
        m.add(1, 0, &id, 2.0);
        let order = m.min_degree_order();
        assert!(m.symbolic(&order).solve(&m, &[[1.0; 3]; 2]).is_none());
        // A block with nothing on its diagonal, too.
        let empty = BlockMatrix::new(1);
        assert!(empty.symbolic(&[0]).solve(&empty, &[[1.0; 3]]).is_none());
    }
}
