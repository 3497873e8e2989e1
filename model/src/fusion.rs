//! Modality fusion in the shared latent space (LiDAR-BIND, paper §III): embeddings of
//! different modalities are added after normalisation, so the fused direction is the mean
//! direction; a modality whose embedding deviates in angle from the others by more than a
//! threshold is flagged anomalous and left out (adaptive fusion).
//!
//! Works per sample on flattened latents (`[C·h·w]` vectors); the decoder was trained on raw
//! LiDAR latents, so the fused unit vector is rescaled to the mean norm of its inputs before
//! decoding.

/// Default anomaly threshold: the angle between a modality's embedding and the others' mean
/// direction beyond which it is dropped, degrees. The paper gives no number; 90° flags only
/// embeddings pointing away from the others, as a tighter threshold mostly drops good
/// modalities (history: docs/tuning-history.md#anomaly-threshold).
pub const DEFAULT_ANOMALY_DEG: f64 = 90.0;

fn norm(v: &[f32]) -> f64 {
    v.iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>()
        .sqrt()
}

/// Angle between two vectors, degrees (90 if either is zero).
pub fn angle_deg(a: &[f32], b: &[f32]) -> f64 {
    let (na, nb) = (norm(a), norm(b));
    if na == 0.0 || nb == 0.0 {
        return 90.0;
    }
    let dot: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Cosine similarity of two vectors (0 if either is zero).
pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    angle_deg(a, b).to_radians().cos()
}

/// Sum of the unit vectors of `members`, rescaled to their mean norm.
fn add_normalised(members: &[&[f32]]) -> Vec<f32> {
    let dim = members[0].len();
    let mut sum = vec![0.0f64; dim];
    let mut mean_norm = 0.0;
    for m in members {
        let n = norm(m).max(1e-12);
        mean_norm += n / members.len() as f64;
        for (s, &x) in sum.iter_mut().zip(m.iter()) {
            *s += f64::from(x) / n;
        }
    }
    let total = sum.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
    sum.iter().map(|x| (x / total * mean_norm) as f32).collect()
}

/// The outcome of fusing one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Fused {
    /// The fused latent.
    pub latent: Vec<f32>,
    /// Per input, whether it was flagged anomalous and dropped.
    pub flagged: Vec<bool>,
    /// Per input, its angle to the mean direction of the other inputs, degrees.
    pub deviation_deg: Vec<f64>,
}

/// Fuses the embeddings of one sample (one per modality).
///
/// With three or more inputs each is compared with the fused direction of the others
/// (leave-one-out); those beyond `threshold_deg` are dropped. With two there is no majority:
/// if they disagree beyond the threshold, the one that moved further from `previous` (the
/// last fused latent of the sequence, when given) is dropped, otherwise both are kept. At
/// least one input always survives.
pub fn fuse(inputs: &[&[f32]], threshold_deg: f64, previous: Option<&[f32]>) -> Fused {
    assert!(!inputs.is_empty(), "fusion needs at least one embedding");
    let n = inputs.len();
    let mut deviation = vec![0.0; n];
    let mut flagged = vec![false; n];
    if n == 2 {
        let a = angle_deg(inputs[0], inputs[1]);
        deviation = vec![a, a];
        if a > threshold_deg
            && let Some(prev) = previous
        {
            let d0 = angle_deg(inputs[0], prev);
            let d1 = angle_deg(inputs[1], prev);
            flagged[if d0 > d1 { 0 } else { 1 }] = true;
        }
    } else if n > 2 {
        for k in 0..n {
            let others: Vec<&[f32]> = (0..n).filter(|&j| j != k).map(|j| inputs[j]).collect();
            deviation[k] = angle_deg(inputs[k], &add_normalised(&others));
            flagged[k] = deviation[k] > threshold_deg;
        }
        if flagged.iter().all(|&f| f) {
            // Everything disagrees: keep the one closest to the rest.
            let best = (0..n)
                .min_by(|&a, &b| deviation[a].total_cmp(&deviation[b]))
                .unwrap_or(0);
            flagged[best] = false;
        }
    }
    let kept: Vec<&[f32]> = (0..n).filter(|&k| !flagged[k]).map(|k| inputs[k]).collect();
    Fused {
        latent: add_normalised(&kept),
        flagged,
        deviation_deg: deviation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fusion_adds_unit_vectors_and_keeps_the_mean_norm() {
        // (2, 0) and (0, 4): unit sum (1, 1)/√2, mean norm 3.
        let f = fuse(&[&[2.0, 0.0], &[0.0, 4.0]], 100.0, None);
        let s = 3.0 / 2f32.sqrt();
        assert!((f.latent[0] - s).abs() < 1e-5 && (f.latent[1] - s).abs() < 1e-5);
        assert_eq!(f.flagged, vec![false, false]);
        assert!((f.deviation_deg[0] - 90.0).abs() < 1e-9);
    }

    #[test]
    fn the_deviating_modality_of_three_is_dropped() {
        let good = [1.0f32, 0.1, 0.0];
        let also = [1.0f32, -0.1, 0.0];
        let bad = [0.0f32, 0.0, 1.0];
        let f = fuse(&[&good, &bad, &also], 60.0, None);
        assert_eq!(f.flagged, vec![false, true, false]);
        // The good ones sit ~45° from the mean of (other good, bad); the bad one ~90° from the goods.
        assert!(
            f.deviation_deg[1] > 85.0 && f.deviation_deg[0] < 50.0,
            "{:?}",
            f.deviation_deg
        );
        assert!(f.latent[2].abs() < 1e-6, "{:?}", f.latent);
    }

    #[test]
    fn of_two_disagreeing_the_one_that_jumped_is_dropped() {
        let steady = [1.0f32, 0.0];
        let jumped = [0.0f32, 1.0];
        let prev = [0.9f32, 0.1];
        let f = fuse(&[&jumped, &steady], 45.0, Some(&prev));
        assert_eq!(f.flagged, vec![true, false]);
        assert_eq!(f.latent, vec![1.0, 0.0]);
        // Without history both stay.
        let f = fuse(&[&jumped, &steady], 45.0, None);
        assert_eq!(f.flagged, vec![false, false]);
    }
}
