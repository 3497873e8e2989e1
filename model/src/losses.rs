//! The training objectives of LiDAR-BIND-T, each a pure function of tensors.
//!
//! Embeddings are `[batch, dim]` (a latent flattened); heatmaps are `[batch, 1, rows, cols]`
//! in [0, 1]. Every loss returns a scalar tensor (`[1]`) so it can be summed and
//! back-propagated.

use burn::tensor::Tensor;
use burn::tensor::activation::{log_sigmoid, log_softmax, softmax};
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;

/// Guards divisions by a norm and logarithms of probabilities.
const EPS: f64 = 1e-8;

/// Row-wise L2 normalisation of `[batch, dim]` embeddings.
pub fn normalise(e: Tensor<2>) -> Tensor<2> {
    let norm = e.clone().powf_scalar(2.0).sum_dim(1).sqrt().clamp_min(EPS);
    e / norm
}

/// Cosine similarity of matching rows of `a` and `b`, `[batch, dim]` → `[batch]`.
pub fn cosine(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    (normalise(a) * normalise(b)).sum_dim(1).squeeze_dim(1)
}

/// Temporal similarity `L_sim = 1 − cos(e_t, e_{t−1})`, averaged over the batch (paper,
/// "Embedding Similarity Between Consecutive Measurements").
pub fn temporal_similarity(e_t: Tensor<2>, e_prev: Tensor<2>) -> Tensor<1> {
    alignment(e_t, e_prev)
}

/// Alignment `1 − cos(e, e_L)` of translated embeddings with their LiDAR embeddings, averaged
/// over the batch: 0 when each points along its LiDAR embedding, 2 when opposite (the same
/// measure as [`temporal_similarity`], between other pairs).
pub fn alignment(e: Tensor<2>, e_lidar: Tensor<2>) -> Tensor<1> {
    cosine(e, e_lidar).neg().add_scalar(1.0).mean()
}

/// Latent regression `‖e − e_L‖² / ‖e_L‖²` (relative squared error, so independent of the
/// latent's scale), averaged over the batch.
pub fn latent_regression(e: Tensor<2>, e_lidar: Tensor<2>) -> Tensor<1> {
    let error = (e - e_lidar.clone()).powf_scalar(2.0).sum_dim(1);
    let scale = e_lidar.powf_scalar(2.0).sum_dim(1).clamp_min(EPS);
    (error / scale).squeeze_dim::<1>(1).mean()
}

/// Cosine-similarity logits `s_ij = cos(q_i, k_j) / τ`, `[batch, batch]`.
fn cosine_logits(queries: Tensor<2>, keys: Tensor<2>, temperature: f64) -> Tensor<2> {
    normalise(queries).matmul(normalise(keys).transpose()) / temperature
}

/// Mean of the diagonal of a square `[n, n]` matrix.
fn diagonal_mean(m: Tensor<2>) -> Tensor<1> {
    let [n, _] = m.dims();
    let eye = Tensor::<2>::eye(n, &m.device());
    (m * eye).sum() / n as f64
}

/// InfoNCE (Oord et al. 2018) with cosine logits, in-batch negatives and temperature `τ`,
/// symmetric as in CLIP/ImageBind (which LiDAR-BIND follows): the mean of the
/// query→key and key→query cross-entropies with the matching row as the positive,
/// `L = −½ mean_i [log softmax_j(s_ij)_i + log softmax_j(s_ji)_i]`.
pub fn info_nce(queries: Tensor<2>, keys: Tensor<2>, temperature: f64) -> Tensor<1> {
    let logits = cosine_logits(queries, keys, temperature);
    let rows = diagonal_mean(log_softmax(logits.clone(), 1));
    let cols = diagonal_mean(log_softmax(logits, 0));
    (rows + cols).neg() / 2.0
}

/// The modified InfoNCE of the embedding-loss ablation: each negative pair `(i, j)` counts
/// with weight `w_ij = 1 − max(0, cos(l_i, l_j))`, so samples whose LiDAR embeddings are
/// similar (spatially or temporally close) are barely pushed apart; positives keep weight 1.
/// `L = −mean_i log( e^{s_ii} / (e^{s_ii} + Σ_{j≠i} w_ij e^{s_ij}) )`, both directions
/// averaged as in [`info_nce`]. `lidar` is the frozen LiDAR embedding of each row.
pub fn info_nce_modified(
    queries: Tensor<2>,
    keys: Tensor<2>,
    lidar: Tensor<2>,
    temperature: f64,
) -> Tensor<1> {
    let logits = cosine_logits(queries, keys, temperature);
    let [n, _] = logits.dims();
    let device = logits.device();
    let l = normalise(lidar);
    let similarity = l.clone().matmul(l.transpose()).clamp_min(0.0);
    let eye = Tensor::<2>::eye(n, &device);
    // Diagonal weight 1, off-diagonal 1 − sim; log w is added to the logits (w ≥ EPS).
    let weights = (similarity.neg().add_scalar(1.0) * eye.clone().neg().add_scalar(1.0) + eye)
        .clamp_min(EPS)
        .detach();
    let weighted = logits + weights.log();
    let rows = diagonal_mean(log_softmax(weighted.clone(), 1));
    let cols = diagonal_mean(log_softmax(weighted.transpose(), 1));
    (rows + cols).neg() / 2.0
}

/// Reconstruction loss: binary cross-entropy of predicted logits against target heatmaps in
/// [0, 1], with occupied pixels (target > 0) weighted `positive_weight` times — a LiDAR
/// heatmap is ~2 % occupied, and unweighted BCE learns the empty image.
///
/// `bce = −[y log σ(x) + (1 − y) log(1 − σ(x))]`, computed with log-sigmoids for stability.
pub fn reconstruction(logits: Tensor<4>, target: Tensor<4>, positive_weight: f64) -> Tensor<1> {
    reconstruction_weighted(logits, target, positive_weight).0
}

/// [`reconstruction`] and the sum of its pixel weights (the denominator of its weighted mean,
/// which a batch computed in parts needs to combine the parts' losses).
pub fn reconstruction_weighted(
    logits: Tensor<4>,
    target: Tensor<4>,
    positive_weight: f64,
) -> (Tensor<1>, f64) {
    let log_p = log_sigmoid(logits.clone());
    let log_not_p = log_sigmoid(logits.neg());
    let bce = (target.clone() * log_p + target.clone().neg().add_scalar(1.0) * log_not_p).neg();
    let weight = target.greater_elem(0.0).float() * (positive_weight - 1.0) + 1.0;
    let weight_sum = weight.clone().sum();
    let total = weight_sum.clone().into_scalar::<f32>() as f64;
    ((bce * weight).sum() / weight_sum, total)
}

/// The 2D cross-correlation `C(a, b)[u, v] = Σ_{r,c} a[r + u, c + v] · b[r, c]` of each pair
/// of frames, for displacements `u, v ∈ [−d, d]` (`d = max_shift_px`), with `a` zero-padded.
/// `[batch, 1, rows, cols]` ×2 → `[batch, 2d + 1, 2d + 1]`. One grouped convolution: the
/// batch becomes the channel axis and each `b` is its own group's kernel.
pub fn cross_correlation(a: Tensor<4>, b: Tensor<4>, max_shift_px: usize) -> Tensor<3> {
    let [n, _, rows, cols] = a.dims();
    let input = a.reshape([1, n, rows, cols]);
    let d = max_shift_px;
    let out = conv2d(input, b, None, ConvOptions::new([1, 1], [d, d], [1, 1], n));
    out.reshape([n, 2 * d + 1, 2 * d + 1])
}

/// The separable 2D softmax `Ŝ` of the paper: softmax over rows times softmax over columns,
/// renormalised to sum to 1 so it is a distribution over displacements. `[b, h, w]` → same.
pub fn separable_softmax(c: Tensor<3>) -> Tensor<3> {
    let q = softmax(c.clone(), 1) * softmax(c, 2);
    let total = q.clone().sum_dim(2).sum_dim(1);
    q / total
}

/// Transformation consistency `L_T = KL(Q_l ‖ Q_p)`, `Q = Ŝ(C(x_t, x_{t−1}))` (paper,
/// "Prediction Transformation Consistency"), averaged over the batch. `pred_*` are predicted
/// heatmaps (probabilities), `lidar_*` the ground-truth LiDAR heatmaps of the same instants.
pub fn transformation_consistency(
    pred_t: Tensor<4>,
    pred_prev: Tensor<4>,
    lidar_t: Tensor<4>,
    lidar_prev: Tensor<4>,
    max_shift_px: usize,
) -> Tensor<1> {
    let [n, ..] = pred_t.dims();
    let q_p = separable_softmax(cross_correlation(pred_t, pred_prev, max_shift_px));
    let q_l = separable_softmax(cross_correlation(lidar_t, lidar_prev, max_shift_px)).detach();
    let kl = q_l.clone() * (q_l.add_scalar(EPS).log() - q_p.add_scalar(EPS).log());
    kl.sum() / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn device() -> Device {
        Device::flex()
    }

    fn t2(rows: &[&[f32]]) -> Tensor<2> {
        let n = rows.len();
        let m = rows[0].len();
        let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        Tensor::from_data(TensorData::new(flat, [n, m]), &device())
    }

    fn scalar(t: Tensor<1>) -> f64 {
        t.into_data().try_to_vec::<f32>().expect("f32")[0] as f64
    }

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    #[test]
    fn alignment_and_latent_regression_known_answers() {
        let lidar = t2(&[&[3.0, 4.0], &[0.0, 2.0]]);
        // Each translation along its LiDAR embedding at twice its length: aligned (0), relative
        // error 1 each.
        let twice = t2(&[&[6.0, 8.0], &[0.0, 4.0]]);
        close(scalar(alignment(twice.clone(), lidar.clone())), 0.0, 1e-6);
        close(scalar(latent_regression(twice, lidar.clone())), 1.0, 1e-6);
        // Orthogonal (1 − 0) and opposite (1 − (−1)): mean 1.5; errors ‖(4,−3)−(3,4)‖²/25 = 2
        // and ‖(0,−2)−(0,2)‖²/4 = 4: mean 3.
        let off = t2(&[&[4.0, -3.0], &[0.0, -2.0]]);
        close(scalar(alignment(off.clone(), lidar.clone())), 1.5, 1e-6);
        close(scalar(latent_regression(off, lidar.clone())), 3.0, 1e-6);
        close(scalar(latent_regression(lidar.clone(), lidar)), 0.0, 1e-9);
    }

    #[test]
    fn temporal_similarity_known_answers() {
        // Identical → 0; orthogonal → 1; opposite → 2; 60° apart → 1 − 0.5.
        let a = t2(&[&[1.0, 0.0], &[1.0, 0.0], &[1.0, 0.0], &[2.0, 0.0]]);
        let b = t2(&[
            &[3.0, 0.0],
            &[0.0, 1.0],
            &[-1.0, 0.0],
            &[0.5, 0.75f32.sqrt()],
        ]);
        let per = cosine(a.clone(), b.clone())
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        close(per[0] as f64, 1.0, 1e-6);
        close(per[1] as f64, 0.0, 1e-6);
        close(per[2] as f64, -1.0, 1e-6);
        close(per[3] as f64, 0.5, 1e-6);
        close(
            scalar(temporal_similarity(a, b)),
            (0.0 + 1.0 + 2.0 + 0.5) / 4.0,
            1e-6,
        );
    }

    #[test]
    fn info_nce_known_answer() {
        // q = k = the two unit axes, τ = 0.5: s = [[2, 0], [0, 2]], each row's loss is
        // −log(e² / (e² + 1)) = log(1 + e⁻²), identical in both directions.
        let q = t2(&[&[1.0, 0.0], &[0.0, 1.0]]);
        let expect = (1.0 + (-2.0f64).exp()).ln();
        close(scalar(info_nce(q.clone(), q, 0.5)), expect, 1e-5);

        // Asymmetric case: q = [e0, e0], k = [e0, e1], τ = 1. s = [[1, 0], [1, 0]].
        // rows: i=0: −log(e/(e+1)); i=1: −log(1/(e+1)).
        // cols (softmax over i for fixed j): j=0: s_00 = s_10 = 1 → −log ½; j=1: both 0 → −log ½.
        let q = t2(&[&[1.0, 0.0], &[1.0, 0.0]]);
        let k = t2(&[&[1.0, 0.0], &[0.0, 1.0]]);
        let e = 1f64.exp();
        let rows = (-(e / (e + 1.0)).ln() - (1.0 / (e + 1.0)).ln()) / 2.0;
        let cols = 2f64.ln();
        close(scalar(info_nce(q, k, 1.0)), (rows + cols) / 2.0, 1e-5);
    }

    #[test]
    fn modified_info_nce_down_weights_close_negatives() {
        let q = t2(&[&[1.0, 0.0], &[0.0, 1.0]]);
        // LiDAR embeddings orthogonal → weights 1 → plain InfoNCE.
        let far = t2(&[&[1.0, 0.0], &[0.0, 1.0]]);
        close(
            scalar(info_nce_modified(q.clone(), q.clone(), far, 0.5)),
            scalar(info_nce(q.clone(), q.clone(), 0.5)),
            1e-5,
        );
        // LiDAR embeddings at 60° → off-diagonal weight 1 − 0.5 = 0.5:
        // each row −log(e² / (e² + 0.5)).
        let near = t2(&[&[1.0, 0.0], &[0.5, 0.75f32.sqrt()]]);
        let expect = (1.0 + 0.5 * (-2.0f64).exp()).ln();
        close(
            scalar(info_nce_modified(q.clone(), q, near, 0.5)),
            expect,
            1e-5,
        );
    }

    #[test]
    fn reconstruction_known_answer() {
        // logits 0 → σ = ½ everywhere: bce = log 2 on every pixel whatever the target.
        let logits = Tensor::<4>::zeros([1, 1, 2, 2], &device());
        let target = Tensor::<4>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 0.0], [1, 1, 2, 2]),
            &device(),
        );
        close(
            scalar(reconstruction(logits, target.clone(), 5.0)),
            2f64.ln(),
            1e-6,
        );
        // logit +2 on the occupied pixel, −2 elsewhere, weight 3:
        // (3·log(1 + e⁻²) + 3·log(1 + e⁻²)) / (3 + 3) = log(1 + e⁻²).
        let logits = Tensor::<4>::from_data(
            TensorData::new(vec![2.0f32, -2.0, -2.0, -2.0], [1, 1, 2, 2]),
            &device(),
        );
        close(
            scalar(reconstruction(logits, target, 3.0)),
            (1.0 + (-2.0f64).exp()).ln(),
            1e-6,
        );
    }

    fn image(rows: usize, cols: usize, points: &[(usize, usize)]) -> Tensor<4> {
        let mut v = vec![0.0f32; rows * cols];
        for &(r, c) in points {
            v[r * cols + c] = 1.0;
        }
        Tensor::from_data(TensorData::new(v, [1, 1, rows, cols]), &device())
    }

    #[test]
    fn cross_correlation_peaks_at_the_shift() {
        // b has a point at (5, 6); a is b moved by (+2, −1): the peak is at u = 2, v = −1,
        // i.e. index (d + 2, d − 1), and its value is 1.
        let b = image(12, 12, &[(5, 6), (8, 3)]);
        let a = image(12, 12, &[(7, 5), (10, 2)]);
        let d = 3;
        let c = cross_correlation(a, b, d);
        assert_eq!(c.dims(), [1, 7, 7]);
        let v = c.into_data().try_to_vec::<f32>().expect("f32");
        let (k, peak) = v
            .iter()
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(y.1))
            .expect("non-empty");
        assert_eq!((k / 7, k % 7), (d + 2, d - 1));
        close(*peak as f64, 2.0, 1e-6);
        // The one cross pair within reach: b (8, 3) → a (7, 5) at u = −1, v = +2.
        close(v[(d - 1) * 7 + d + 2] as f64, 1.0, 1e-6);
        assert_eq!(v.iter().filter(|&&x| x > 0.0).count(), 2, "{v:?}");
    }

    #[test]
    fn separable_softmax_is_a_distribution_and_the_product_of_marginals() {
        let c = Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32, 1.0, 2.0, 0.5], [1, 2, 2]),
            &device(),
        );
        let q = separable_softmax(c)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        // softmax over rows (dim 1) per column: col0 [0, 2] → [1/(1+e²), e²/(1+e²)];
        // col1 [1, 0.5] → [e/(e+√e), √e/(e+√e)]. Over columns per row: row0 [0, 1],
        // row1 [2, 0.5]. Multiply, renormalise.
        let e = 1f64.exp();
        let sr = [
            [1.0 / (1.0 + e * e), e / (e + e.sqrt())],
            [e * e / (1.0 + e * e), e.sqrt() / (e + e.sqrt())],
        ];
        let sc = [
            [1.0 / (1.0 + e), e / (1.0 + e)],
            [e * e / (e * e + e.sqrt()), e.sqrt() / (e * e + e.sqrt())],
        ];
        let raw: Vec<f64> = (0..4)
            .map(|k| sr[k / 2][k % 2] * sc[k / 2][k % 2])
            .collect();
        let total: f64 = raw.iter().sum();
        for k in 0..4 {
            close(q[k] as f64, raw[k] / total, 1e-6);
        }
    }

    #[test]
    fn transformation_consistency_is_zero_for_matching_motion_and_positive_otherwise() {
        let lidar_prev = image(10, 10, &[(4, 4), (2, 7)]);
        let lidar_t = image(10, 10, &[(5, 4), (3, 7)]);
        // The prediction moves like the LiDAR (other content, same shift) → KL = 0.
        let pred_prev = image(10, 10, &[(6, 2), (1, 1)]);
        let pred_t = image(10, 10, &[(7, 2), (2, 1)]);
        let same = transformation_consistency(
            pred_t,
            pred_prev.clone(),
            lidar_t.clone(),
            lidar_prev.clone(),
            2,
        );
        close(scalar(same), 0.0, 1e-5);
        // A prediction that stands still while the LiDAR moves → KL > 0.
        let still =
            transformation_consistency(pred_prev.clone(), pred_prev, lidar_t, lidar_prev, 2);
        assert!(scalar(still) > 0.1);
    }
}
