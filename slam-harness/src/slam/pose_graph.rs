//! The pose graph of submaps and scan nodes, optimised by sparse Gauss–Newton.
//!
//! As Cartographer's 2D pose graph (Hess et al., ICRA 2016, §V, Eq. (SPA)): variables are the
//! global poses of submaps Ξᵐ and of nodes Ξˢ; every constraint relates one submap and one
//! node, ξᵢⱼ = submap_from_node measured by scan matching, with residual
//! E = [R(−θᵢ)(tⱼ − tᵢ) − t_z, θⱼ − θᵢ − θ_z] scaled by translation and rotation weights, and a
//! Huber loss on loop closures. Because no constraint joins two nodes, the node blocks of the
//! normal equations are 3 × 3 and independent: they are eliminated by the Schur complement,
//! leaving a sparse system over the submaps (two share a block where a node is constrained to
//! both), solved by block Cholesky in minimum-degree order (`block_cholesky.rs`) with
//! Levenberg–Marquardt damping. Submap 0 is held fixed (the gauge).

// Index loops below mirror the matrix algebra they implement.
#![allow(clippy::needless_range_loop)]

use crate::slam::block_cholesky::{BlockMatrix, M3, Symbolic};
use glam::DVec2;
use sim::Pose2;
use sim::pose::wrap_angle;

/// A measured relation between a submap and a node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constraint {
    /// Submap index.
    pub submap: usize,
    /// Node index.
    pub node: usize,
    /// `submap_from_node` as measured.
    pub relative: Pose2,
    /// Translation weight (1/σ), per metre.
    pub translation_weight: f64,
    /// Rotation weight (1/σ), per radian.
    pub rotation_weight: f64,
    /// Huber scale on the weighted residual norm, for loop closures.
    pub huber: Option<f64>,
}

/// What an optimisation ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optimized {
    /// The final cost.
    pub cost: f64,
    /// Block updates one factorisation of its reduced system makes (the fill-in's measure
    /// of its work: each is a 3 × 3 product).
    pub factor_updates: usize,
}

/// Submap and node poses with their constraints.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseGraph {
    /// Global submap poses.
    pub submaps: Vec<Pose2>,
    /// Global node poses.
    pub nodes: Vec<Pose2>,
    /// Constraints.
    pub constraints: Vec<Constraint>,
}

/// The node's position in the submap frame, R(−θ_s)(t_n − t_s).
fn in_submap(s: Pose2, n: Pose2) -> DVec2 {
    let d = DVec2::new(n.x_m - s.x_m, n.y_m - s.y_m);
    let (sin, cos) = s.theta_rad.sin_cos();
    DVec2::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y)
}

/// The weighted residual of a constraint.
fn residual(c: &Constraint, s: Pose2, n: Pose2) -> [f64; 3] {
    let r = in_submap(s, n);
    [
        c.translation_weight * (r.x - c.relative.x_m),
        c.translation_weight * (r.y - c.relative.y_m),
        c.rotation_weight * wrap_angle(n.theta_rad - s.theta_rad - c.relative.theta_rad),
    ]
}

/// ∂residual/∂(submap pose) and ∂residual/∂(node pose), rows = residual components.
fn jacobians(c: &Constraint, s: Pose2, n: Pose2) -> (M3, M3) {
    let (sin, cos) = s.theta_rad.sin_cos();
    let (wt, wr) = (c.translation_weight, c.rotation_weight);
    let r = in_submap(s, n);
    // R(−θ) = [[cos, sin], [−sin, cos]]; ∂(R(−θ) d)/∂θ = (r_y, −r_x).
    let js = [
        [-wt * cos, -wt * sin, wt * r.y],
        [wt * sin, -wt * cos, -wt * r.x],
        [0.0, 0.0, -wr],
    ];
    let jn = [
        [wt * cos, wt * sin, 0.0],
        [-wt * sin, wt * cos, 0.0],
        [0.0, 0.0, wr],
    ];
    (js, jn)
}

fn mul_tt(a: &M3, b: &M3) -> M3 {
    // aᵀ b
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[k][i] * b[k][j]).sum();
        }
    }
    out
}

fn mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn inv3(m: &M3) -> Option<M3> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-300 {
        return None;
    }
    let c = |i: usize, j: usize| {
        let (a, b) = ((i + 1) % 3, (i + 2) % 3);
        let (x, y) = ((j + 1) % 3, (j + 2) % 3);
        m[a][x] * m[b][y] - m[a][y] * m[b][x]
    };
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[j][i] = c(i, j) / det;
        }
    }
    Some(out)
}

impl PoseGraph {
    fn cost(&self, submaps: &[Pose2], nodes: &[Pose2]) -> f64 {
        self.constraints
            .iter()
            .map(|c| {
                let e = residual(c, submaps[c.submap], nodes[c.node]);
                let sq = e.iter().map(|v| v * v).sum::<f64>();
                match c.huber {
                    Some(k) if sq.sqrt() > k => 2.0 * k * sq.sqrt() - k * k,
                    _ => sq,
                }
            })
            .sum()
    }

    /// Optimises all poses but submap 0's.
    pub fn optimize(&mut self, iterations: usize) -> Optimized {
        let ks = self.submaps.len();
        if ks < 2 || self.constraints.is_empty() {
            return Optimized {
                cost: self.cost(&self.submaps, &self.nodes),
                factor_updates: 0,
            };
        }
        let mut lambda = 1e-4;
        let mut cost = self.cost(&self.submaps, &self.nodes);
        // The reduced system's sparsity is the constraints', the same every iteration: one
        // elimination order and factor structure serve them all.
        let mut symbolic: Option<Symbolic> = None;
        for _ in 0..iterations {
            let normal = self.normal_equations();
            let schur = normal.schur(lambda);
            if !symbolic.as_ref().is_some_and(|s| s.fits(&schur.matrix)) {
                symbolic = Some(schur.matrix.symbolic(&schur.matrix.min_degree_order()));
            }
            let structure = symbolic.as_ref().expect("set above");
            let Some(ds) = schur.solve(lambda, structure) else {
                lambda *= 10.0;
                continue;
            };
            let mut submaps = self.submaps.clone();
            for k in 1..ks {
                let s = submaps[k];
                submaps[k] = Pose2::new(
                    s.x_m + ds[3 * k - 3],
                    s.y_m + ds[3 * k - 2],
                    s.theta_rad + ds[3 * k - 1],
                );
            }
            let mut nodes = self.nodes.clone();
            for (j, node) in nodes.iter_mut().enumerate() {
                let dn = normal.node_step(j, &schur.hnn_inv[j], &ds);
                *node = Pose2::new(node.x_m + dn[0], node.y_m + dn[1], node.theta_rad + dn[2]);
            }
            let new_cost = self.cost(&submaps, &nodes);
            if new_cost < cost {
                let done = (cost - new_cost) < 1e-9 * cost.max(1e-12);
                self.submaps = submaps;
                self.nodes = nodes;
                cost = new_cost;
                lambda = (lambda * 0.3).max(1e-12);
                if done {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        Optimized {
            cost,
            factor_updates: symbolic.map_or(0, |s| s.updates()),
        }
    }

    /// The Gauss-Newton normal equations at the current poses (Huber-weighted), with the node
    /// blocks kept apart for the Schur complement.
    fn normal_equations(&self) -> NormalEquations {
        let (ks, kn) = (self.submaps.len(), self.nodes.len());
        let mut eq = NormalEquations {
            submaps: ks,
            hss: vec![[[0.0f64; 3]; 3]; ks],
            bs: vec![0.0f64; 3 * ks],
            hnn: vec![[[0.0f64; 3]; 3]; kn],
            bn: vec![[0.0f64; 3]; kn],
            hsn: vec![Vec::new(); kn],
        };
        for c in &self.constraints {
            let (s, n) = (self.submaps[c.submap], self.nodes[c.node]);
            let e = residual(c, s, n);
            let (js, jn) = jacobians(c, s, n);
            let norm = e.iter().map(|v| v * v).sum::<f64>().sqrt();
            let w = match c.huber {
                Some(k) if norm > k => k / norm,
                _ => 1.0,
            };
            let mut hss_c = mul_tt(&js, &js);
            let mut hsn_c = mul_tt(&js, &jn);
            let mut hnn_c = mul_tt(&jn, &jn);
            for m in [&mut hss_c, &mut hsn_c, &mut hnn_c] {
                for row in m.iter_mut() {
                    for v in row.iter_mut() {
                        *v *= w;
                    }
                }
            }
            let (k, j) = (c.submap, c.node);
            for a in 0..3 {
                eq.bs[3 * k + a] += w * (0..3).map(|r| js[r][a] * e[r]).sum::<f64>();
                eq.bn[j][a] += w * (0..3).map(|r| jn[r][a] * e[r]).sum::<f64>();
                for b in 0..3 {
                    eq.hss[k][a][b] += hss_c[a][b];
                    eq.hnn[j][a][b] += hnn_c[a][b];
                }
            }
            match eq.hsn[j].iter_mut().find(|(kk, _)| *kk == k) {
                Some((_, m)) => {
                    for a in 0..3 {
                        for b in 0..3 {
                            m[a][b] += hsn_c[a][b];
                        }
                    }
                }
                None => eq.hsn[j].push((k, hsn_c)),
            }
        }
        eq
    }
}

/// `H δ = −b` over submaps `s` and nodes `n`, as blocks: `H_ss` and `H_nn` block-diagonal
/// (every constraint joins one submap and one node), `H_sn` sparse per node.
struct NormalEquations {
    /// Submaps.
    submaps: usize,
    /// `H_kk` per submap.
    hss: Vec<M3>,
    /// `b_s`.
    bs: Vec<f64>,
    /// `H_jj` per node.
    hnn: Vec<M3>,
    /// `b_j` per node.
    bn: Vec<[f64; 3]>,
    /// `H_kj` per node `j`: (submap `k`, block).
    hsn: Vec<Vec<(usize, M3)>>,
}

/// The reduced system on the submaps after eliminating the nodes, submap 0 (held fixed) left
/// out: block k − 1 is submap k.
struct Schur {
    /// `H_ss − Σ_j H_sj H_jj⁻¹ H_js`, sparse: submaps k and l share a block where some node
    /// is constrained to both.
    matrix: BlockMatrix,
    /// `b_s − Σ_j H_sj H_jj⁻¹ b_j`.
    rhs: Vec<[f64; 3]>,
    /// The damped `H_jj⁻¹` per node (zero where singular).
    hnn_inv: Vec<M3>,
}

impl NormalEquations {
    /// Eliminates the nodes, each `H_jj` damped by `lambda` (Levenberg-Marquardt).
    fn schur(&self, lambda: f64) -> Schur {
        let ks = self.submaps;
        let kn = self.hnn.len();
        let mut matrix = BlockMatrix::new(ks - 1);
        for k in 1..ks {
            matrix.add(k - 1, k - 1, &self.hss[k], 1.0);
        }
        let mut rhs: Vec<[f64; 3]> = (1..ks)
            .map(|k| [self.bs[3 * k], self.bs[3 * k + 1], self.bs[3 * k + 2]])
            .collect();
        let mut hnn_inv = vec![[[0.0f64; 3]; 3]; kn];
        for j in 0..kn {
            let mut h = self.hnn[j];
            for (a, row) in h.iter_mut().enumerate() {
                row[a] += lambda * row[a].max(1e-9) + 1e-12;
            }
            let Some(inv) = inv3(&h) else { continue };
            hnn_inv[j] = inv;
            for &(k, ref hkj) in self.hsn[j].iter().filter(|(k, _)| *k > 0) {
                let hkj_inv = mul(hkj, &inv);
                for a in 0..3 {
                    rhs[k - 1][a] -= (0..3).map(|b| hkj_inv[a][b] * self.bn[j][b]).sum::<f64>();
                }
                for &(l, ref hlj) in self.hsn[j].iter().filter(|(l, _)| *l > 0) {
                    // H_kj H_jj⁻¹ H_jl, H_jl = H_ljᵀ.
                    let block: M3 = std::array::from_fn(|a| {
                        std::array::from_fn(|b| (0..3).map(|m| hkj_inv[a][m] * hlj[b][m]).sum())
                    });
                    matrix.add(k - 1, l - 1, &block, -1.0);
                }
            }
        }
        Schur {
            matrix,
            rhs,
            hnn_inv,
        }
    }

    /// Node `j`'s step given the submaps' `ds` (submap 0 fixed): `H_jj⁻¹ (−b_j − Σ_k H_jk δs_k)`.
    fn node_step(&self, j: usize, hnn_inv: &M3, ds: &[f64]) -> [f64; 3] {
        let mut rhs_j = [-self.bn[j][0], -self.bn[j][1], -self.bn[j][2]];
        for &(k, ref hkj) in &self.hsn[j] {
            if k == 0 {
                continue;
            }
            for a in 0..3 {
                // H_jk δs_k, H_jk = H_kjᵀ.
                rhs_j[a] -= (0..3).map(|b| hkj[b][a] * ds[3 * k - 3 + b]).sum::<f64>();
            }
        }
        [0, 1, 2].map(|a| (0..3).map(|b| hnn_inv[a][b] * rhs_j[b]).sum())
    }
}

impl Schur {
    /// The submaps' step with submap 0 fixed (its rows and columns left out), damped by
    /// `lambda`, factorised with `structure` (the matrix's); `None` if the system is not
    /// positive definite.
    fn solve(&self, lambda: f64, structure: &Symbolic) -> Option<Vec<f64>> {
        let mut damped = self.matrix.clone();
        for i in 0..damped.len() {
            let d = damped.get(i, i);
            let add: M3 = std::array::from_fn(|a| {
                std::array::from_fn(|b| {
                    if a == b {
                        lambda * d[a][a].max(1e-9) + 1e-12
                    } else {
                        0.0
                    }
                })
            });
            damped.add(i, i, &add, 1.0);
        }
        let rhs: Vec<[f64; 3]> = self.rhs.iter().map(|r| r.map(|v| -v)).collect();
        let x = structure.solve(&damped, &rhs)?;
        Some(x.into_iter().flatten().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constraint(submap: usize, node: usize, relative: Pose2, huber: Option<f64>) -> Constraint {
        Constraint {
            submap,
            node,
            relative,
            translation_weight: 100.0,
            rotation_weight: 100.0,
            huber,
        }
    }

    #[test]
    fn a_loop_closure_pulls_a_drifted_chain_back() {
        // Truth: submaps on a square 4 m a side; node j sits at submap j (and is also seen
        // from submap j+1); node 4 closes the loop at submap 0.
        let truth: Vec<Pose2> = (0..4)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_2;
                let c = [
                    DVec2::ZERO,
                    DVec2::new(4.0, 0.0),
                    DVec2::new(4.0, 4.0),
                    DVec2::new(0.0, 4.0),
                ][k];
                Pose2::new(c.x, c.y, a)
            })
            .collect();
        let node_truth: Vec<Pose2> = (0..5)
            .map(|j| truth[j % 4] * Pose2::new(0.2, 0.1, 0.0))
            .collect();
        let mut g = PoseGraph {
            // Drifted initial guesses.
            submaps: truth
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    Pose2::new(
                        p.x_m + 0.1 * k as f64,
                        p.y_m - 0.08 * k as f64,
                        p.theta_rad + 0.02 * k as f64,
                    )
                })
                .collect(),
            nodes: node_truth
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    Pose2::new(
                        p.x_m + 0.12 * j as f64,
                        p.y_m,
                        p.theta_rad - 0.03 * j as f64,
                    )
                })
                .collect(),
            constraints: Vec::new(),
        };
        for j in 0..5 {
            let own = j % 4;
            g.constraints.push(constraint(
                own,
                j,
                truth[own].inverse() * node_truth[j],
                None,
            ));
            if j + 1 < 4 {
                g.constraints.push(constraint(
                    j + 1,
                    j,
                    truth[j + 1].inverse() * node_truth[j],
                    None,
                ));
            }
        }
        g.constraints.push(constraint(
            0,
            3,
            truth[0].inverse() * node_truth[3],
            Some(10.0),
        ));
        let cost = g.optimize(50).cost;
        assert!(cost < 1e-12, "{cost}");
        for (k, s) in g.submaps.iter().enumerate() {
            assert!(
                s.translation().distance(truth[k].translation()) < 1e-6,
                "{k}: {s:?}"
            );
        }
        for (j, n) in g.nodes.iter().enumerate() {
            assert!(
                n.translation().distance(node_truth[j].translation()) < 1e-6,
                "{j}: {n:?}"
            );
        }
    }
}
