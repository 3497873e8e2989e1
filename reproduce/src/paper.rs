//! The paper's own numbers (`lidar-bind-t-paper.tex`, Table II "Temporal-fusion Results"),
//! printed beside ours.

/// One row of the paper's Table II; `None` where the paper prints "-".
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PaperRow {
    pub name: &'static str,
    /// SLAM without odometry: APE mean, std (m), map IoU against L2L's map.
    pub no_odom: [Option<f64>; 3],
    /// SLAM with odometry.
    pub odom: [Option<f64>; 3],
    pub cosine: Option<f64>,
    pub fvmd: Option<f64>,
    pub peak_px: Option<f64>,
    pub psnr_db: Option<f64>,
}

const fn row(
    name: &'static str,
    no_odom: [Option<f64>; 3],
    odom: [Option<f64>; 3],
    rest: [Option<f64>; 4],
) -> PaperRow {
    PaperRow {
        name,
        no_odom,
        odom,
        cosine: rest[0],
        fvmd: rest[1],
        peak_px: rest[2],
        psnr_db: rest[3],
    }
}

/// Table II of the paper, in its row order.
pub const TABLE_II: [PaperRow; 10] = [
    row(
        "LiDAR",
        [Some(0.037), Some(0.020), None],
        [Some(0.037), Some(0.020), None],
        [None, None, None, None],
    ),
    row(
        "L2L",
        [Some(0.057), Some(0.026), Some(1.000)],
        [Some(0.069), Some(0.033), Some(1.000)],
        [Some(1.000), Some(920.005), Some(0.693), Some(45.987)],
    ),
    row(
        "R2L",
        [Some(1.064), Some(0.677), Some(0.347)],
        [Some(0.070), Some(0.053), Some(0.696)],
        [Some(0.308), Some(1737.440), Some(6.021), Some(37.970)],
    ),
    row(
        "S2L",
        [Some(1.517), Some(0.881), Some(0.279)],
        [Some(0.062), Some(0.034), Some(0.540)],
        [Some(0.211), Some(1854.099), Some(11.642), Some(37.401)],
    ),
    row(
        "Fusion",
        [Some(0.077), Some(0.050), Some(0.584)],
        [Some(0.054), Some(0.034), Some(0.737)],
        [Some(0.725), Some(1334.195), Some(2.180), Some(40.338)],
    ),
    row(
        "R2L-BASELINE",
        [Some(0.193), Some(0.148), Some(0.509)],
        [Some(0.097), Some(0.059), Some(0.686)],
        [None, Some(1638.562), Some(8.515), Some(36.887)],
    ),
    row(
        "S2L-BASELINE",
        [Some(0.199), Some(0.099), Some(0.642)],
        [Some(0.097), Some(0.056), Some(0.580)],
        [None, Some(1491.295), Some(5.019), Some(38.174)],
    ),
    row(
        "R2L-T",
        [Some(0.140), Some(0.086), Some(0.448)],
        [Some(0.091), Some(0.061), Some(0.641)],
        [Some(0.803), Some(1287.790), Some(5.230), Some(38.759)],
    ),
    row(
        "S2L-T",
        [Some(0.498), Some(0.321), Some(0.479)],
        [Some(0.086), Some(0.057), Some(0.659)],
        [Some(0.786), Some(1521.766), Some(5.723), Some(37.973)],
    ),
    row(
        "Temporal Fusion",
        [Some(0.077), Some(0.044), Some(0.661)],
        [Some(0.064), Some(0.032), Some(0.679)],
        [Some(0.909), Some(1397.252), Some(4.767), Some(41.095)],
    ),
];

/// The paper's correlations of FVMD and peak distance with the no-odometry APE over its
/// models (§ Experiments): (Spearman ρ, p), (Pearson r, p), (Kendall τ, p).
pub const CORRELATIONS: [(&str, [(f64, f64); 3]); 2] = [
    ("fvmd", [(0.88, 0.0016), (0.76, 0.017), (0.72, 0.0059)]),
    (
        "peak_distance",
        [(0.85, 0.003), (0.73, 0.026), (0.72, 0.0059)],
    ),
];

/// A line of an ablation table: its label and (APE mean, APE std, cosine, FVMD).
pub type AblationLine = (&'static str, [Option<f64>; 4]);

/// The paper's ablation tables by id; the latent-space table gives (APE RMSE, mean, std) and
/// no cosine or FVMD.
pub const ABLATIONS: [(&str, &[AblationLine]); 5] = [
    (
        "window-size",
        &[
            (
                "Temporal Fusion (3)",
                [Some(0.134), Some(0.109), Some(0.797), Some(1579.900)],
            ),
            (
                "Temporal Fusion (5)",
                [Some(0.095), Some(0.054), Some(0.803), Some(1287.790)],
            ),
            (
                "Temporal Fusion (7)",
                [Some(0.305), Some(0.248), Some(0.713), Some(3346.542)],
            ),
            (
                "Windowing (3)",
                [Some(0.158), Some(0.081), Some(0.587), Some(1522.971)],
            ),
            (
                "Windowing (5)",
                [Some(0.154), Some(0.099), Some(0.589), Some(1475.530)],
            ),
            (
                "Windowing (7)",
                [Some(0.218), Some(0.143), Some(0.590), Some(1614.833)],
            ),
        ],
    ),
    (
        "fusion-stage",
        &[
            (
                "Early Fusion",
                [Some(0.120), Some(0.072), Some(0.892), Some(1494.904)],
            ),
            (
                "Latent Fusion",
                [Some(0.095), Some(0.054), Some(0.803), Some(1287.790)],
            ),
        ],
    ),
    (
        "embedding-loss",
        &[
            (
                "InfoNCE",
                [Some(1.026), Some(0.486), Some(0.814), Some(1751.830)],
            ),
            (
                "InfoNCE + Temporal Similarity",
                [Some(0.877), Some(0.436), Some(0.819), Some(1569.666)],
            ),
            (
                "InfoNCE modified",
                [Some(1.370), Some(0.712), Some(0.840), Some(1719.935)],
            ),
        ],
    ),
    (
        "architecture",
        &[
            (
                "Original R2L",
                [Some(1.064), Some(0.677), Some(0.308), Some(1737.440)],
            ),
            (
                "Original R2L with proposed improvements",
                [Some(0.926), Some(0.511), Some(0.574), Some(1704.944)],
            ),
            (
                "New R2L",
                [Some(0.877), Some(0.436), Some(0.819), Some(1569.666)],
            ),
        ],
    ),
    (
        "latent-space",
        &[
            (
                "Radar latent",
                [Some(0.087), Some(0.075), Some(0.043), None],
            ),
            (
                "LiDAR latent",
                [Some(1.710), Some(1.432), Some(0.935), None],
            ),
            (
                "Combined latent",
                [Some(0.133), Some(0.116), Some(0.065), None],
            ),
        ],
    ),
];
