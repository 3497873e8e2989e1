//! The LiDAR's measured fault: glass as a mirror. Clear glass passes the UST-20LX's beam
//! (`lidar`), but a pane also reflects it specularly, and where the mirrored path comes back
//! the scanner reports its length along its own bearing: a phantom of the scene in front of
//! the pane, standing behind it (Yang & Wang, ICRA 2008). It needs the scene, so it acts in
//! [`crate::lidar::Lidar::measure_faulted`], not on recorded scans.

use super::stream::{FrameFaults, frame_faults};
use super::{FaultId, FaultSpec, Layer, Touch, Touched, draw};

/// The LiDAR's measured faults of a spec, on one LiDAR's scans.
#[derive(Debug, Clone)]
pub struct LidarFaults {
    faults: FrameFaults,
}

frame_faults!(LidarFaults);

/// This scan's mirror: which beams meeting glass it reflects.
#[derive(Debug, Clone, Copy)]
pub struct Mirror {
    /// Share of the beams meeting glass that reflect, in [0, 1].
    pub share: f64,
    seed: u64,
    frame: usize,
}

impl Mirror {
    /// Whether beam `beam`'s `pass`-th meeting with glass reflects (keyed: the same beam of
    /// the same scan always decides alike).
    pub fn reflects(&self, beam: u32, pass: u32) -> bool {
        draw(self.seed, self.frame, beam, pass) < self.share
    }
}

impl LidarFaults {
    /// The measured `lidar.*` entries of `spec` (the glass), seeded `seed`.
    pub fn new(spec: &FaultSpec, seed: u64) -> Self {
        LidarFaults {
            faults: FrameFaults::new(&spec.measured(), Layer::Lidar, seed),
        }
    }

    /// The mirror of the current scan, if the glass fault is on.
    pub fn mirror(&self) -> Option<Mirror> {
        let l = self.faults.on(FaultId::LidarGlass)?;
        Some(Mirror {
            share: (l.parameter().abs() / 100.0).clamp(0.0, 1.0),
            seed: l.seed,
            frame: self.faults.frame(),
        })
    }

    /// The touch of the beams the mirror reflected this scan (their indices), if any.
    pub fn touch(&self, mirrored: Vec<u32>) -> Option<Touch> {
        (!mirrored.is_empty()).then(|| {
            self.faults.touch(
                FaultId::LidarGlass,
                Touched::Returns {
                    changed: mirrored,
                    removed: Vec::new(),
                    added: 0,
                },
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::{Lidar, LidarConfig};
    use glam::DVec2;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use sim::Pose2;
    use sim::raycast::SegmentScene;

    /// A pane at x = 1 m, a wall beyond it at x = 3 m and one behind the sensor at x = −2 m.
    fn room() -> SegmentScene {
        SegmentScene::new()
            .with_segment(DVec2::new(1.0, -2.0), DVec2::new(1.0, 2.0), "glass")
            .with_segment(DVec2::new(3.0, -9.0), DVec2::new(3.0, 9.0), "drywall")
            .with_segment(DVec2::new(-2.0, -9.0), DVec2::new(-2.0, 9.0), "drywall")
    }

    fn faults(spec: &str) -> LidarFaults {
        let mut f = LidarFaults::new(&FaultSpec::parse(spec).expect("spec"), 5);
        f.begin(0.0);
        f
    }

    #[test]
    fn glass_mirrors_its_share_of_beams_onto_the_image_of_the_wall_behind() {
        let lidar = Lidar::new(LidarConfig {
            noise: false,
            ..LidarConfig::default()
        });
        let scene = room();
        let scan = |spec: &str| {
            lidar.measure_faulted(
                &scene,
                Pose2::IDENTITY,
                &mut ChaCha8Rng::seed_from_u64(1),
                &faults(spec),
            )
        };
        let (clean, none) = scan("");
        assert!(none.is_empty());
        assert_eq!(
            clean,
            lidar.measure(&scene, Pose2::IDENTITY, &mut ChaCha8Rng::seed_from_u64(1))
        );
        let (faulted, touches) = scan("lidar.glass=5");
        let Touched::Returns { changed, .. } = &touches[0].what else {
            panic!("returns");
        };
        let step = faulted.angle_step_rad;
        let bearing = |k: usize| faulted.angle_min_rad + k as f64 * step;
        // Beams through the pane: |tan θ| < 2, away from its ends.
        let through: Vec<usize> = (0..faulted.ranges_m.len())
            .filter(|&k| bearing(k).cos() > 0.0 && bearing(k).tan().abs() < 1.9)
            .collect();
        for &k in &through {
            let c = bearing(k).cos();
            let (r, r0) = (faulted.ranges_m[k], clean.ranges_m[k]);
            assert!((r0 - 3.0 / c).abs() < 2e-3, "beam {k}: clean {r0}");
            if changed.contains(&(k as u32)) {
                // The wall at x = −2 m mirrored across x = 1 m stands at x = 4 m.
                assert!((r - 4.0 / c).abs() < 2e-3, "beam {k}: mirrored {r}");
            } else {
                assert_eq!(r, r0, "beam {k}");
            }
        }
        let share = changed.len() as f64 / through.len() as f64;
        assert!(
            (share - 0.5).abs() < 0.07,
            "{share} of {} beams",
            through.len()
        );
        // Beams that miss the pane are untouched.
        for k in (0..faulted.ranges_m.len()).filter(|k| !through.contains(k)) {
            if bearing(k).tan().abs() > 2.1 || bearing(k).cos() < 0.0 {
                assert_eq!(faulted.ranges_m[k], clean.ranges_m[k], "beam {k}");
            }
        }
    }
}
