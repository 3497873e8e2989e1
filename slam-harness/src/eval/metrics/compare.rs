//! The heatmap metrics of a predicted sequence against its reference: what `bindsim metrics`
//! reports, and each row of the reproduction tables.

use super::{Image, frames, fvmd};
use sensors::corpus::nearest_index_from;
use sensors::grid::Heatmap;
use serde::Serialize;

/// Frames further apart in time than this are not paired, nanoseconds.
pub const MAX_SKEW_NS: u64 = 20_000_000;

/// The paper's frame and temporal metrics of a prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeatmapMetrics {
    /// Frame pairs compared.
    pub frames: usize,
    /// Mean PSNR over the pairs that differ, dB (`None` if every pair is identical).
    pub psnr_db: Option<f64>,
    /// Pairs whose frames are identical (infinite PSNR, left out of the mean).
    pub identical_frames: usize,
    /// Mean distance between the frame-to-frame correlation-peak shifts, pixels.
    pub peak_distance_px: f64,
    /// Fraction of the prediction's consecutive pairs whose peak moves.
    pub pred_moving_pairs: f64,
    /// The same of the reference.
    pub ref_moving_pairs: f64,
    /// Fréchet Video Motion Distance (`None` with too few clips).
    pub fvmd: Option<f64>,
    /// Clips the FVMD compares.
    pub fvmd_clips: usize,
}

/// Each predicted frame paired with the reference frame nearest in time (the later of two
/// equally near), if within [`MAX_SKEW_NS`]; both lists in time order.
pub fn pair_frames(
    pred: &[(u64, Heatmap)],
    reference: &[(u64, Heatmap)],
) -> (Vec<Image>, Vec<Image>) {
    let mut pairs: (Vec<Image>, Vec<Image>) = (Vec::new(), Vec::new());
    let mut k = 0;
    for (t, h) in pred {
        let Some(nearest) = nearest_index_from(|i| reference[i].0, reference.len(), *t, k) else {
            break;
        };
        k = nearest;
        let (tr, r) = &reference[k];
        if tr.abs_diff(*t) <= MAX_SKEW_NS {
            pairs.0.push(Image::from(h));
            pairs.1.push(Image::from(r));
        }
    }
    pairs
}

/// The metrics of paired frames (`pred[i]` against `reference[i]`); `None` when there are no
/// pairs.
pub fn compare(pred: &[Image], reference: &[Image]) -> Option<HeatmapMetrics> {
    compare_given(pred, reference, None)
}

/// [`compare`], with the reference's FVMD clip features when already computed
/// ([`fvmd::features`] of `reference`): several predictions of one sequence share them.
pub fn compare_given(
    pred: &[Image],
    reference: &[Image],
    ref_clips: Option<&[Vec<f64>]>,
) -> Option<HeatmapMetrics> {
    if pred.is_empty() {
        return None;
    }
    let psnrs: Vec<f64> = pred
        .iter()
        .zip(reference)
        .map(|(a, b)| frames::psnr(a, b))
        .collect();
    let finite: Vec<f64> = psnrs.iter().copied().filter(|v| v.is_finite()).collect();
    let (pred_shifts, ref_shifts) = (frames::peak_shifts(pred), frames::peak_shifts(reference));
    let (pred_clips, computed) = rayon::join(
        || fvmd::features(pred),
        || ref_clips.is_none().then(|| fvmd::features(reference)),
    );
    let ref_clips = ref_clips.or(computed.as_deref()).unwrap_or_default();
    Some(HeatmapMetrics {
        frames: pred.len(),
        psnr_db: (!finite.is_empty()).then(|| finite.iter().sum::<f64>() / finite.len() as f64),
        identical_frames: psnrs.len() - finite.len(),
        peak_distance_px: frames::shift_distance(&pred_shifts, &ref_shifts),
        pred_moving_pairs: frames::moving_fraction(&pred_shifts),
        ref_moving_pairs: frames::moving_fraction(&ref_shifts),
        fvmd: fvmd::fvmd_of_features(&pred_clips, ref_clips),
        fvmd_clips: ref_clips.len(),
    })
}
