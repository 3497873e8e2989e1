//! Timestamped planar trajectories and the TUM trajectory format.
//!
//! TUM format (Sturm et al., "A benchmark for the evaluation of RGB-D SLAM systems", IROS
//! 2012; read by the evo tool): one pose per line, `t x y z qx qy qz qw`, t in seconds,
//! `#` comments. Planar poses have z = 0 and a rotation about z.

use sim::Pose2;
use std::fmt::Write as _;
use std::path::Path;

/// A pose at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    /// Time, seconds.
    pub t_s: f64,
    /// The pose.
    pub pose: Pose2,
}

/// A trajectory: poses in increasing time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// The poses.
    pub poses: Vec<Stamped>,
}

/// A TUM file that cannot be read, with where and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct TumError {
    /// The file.
    pub file: String,
    /// 1-based line (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Length of the path through the positions, metres.
    pub fn path_length_m(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| w[0].pose.translation().distance(w[1].pose.translation()))
            .sum()
    }

    /// The trajectory in TUM format.
    pub fn to_tum(&self) -> String {
        let mut out = String::from("# t x y z qx qy qz qw\n");
        for s in &self.poses {
            let half = 0.5 * s.pose.theta_rad;
            let _ = writeln!(
                out,
                "{:.9} {:.6} {:.6} 0 0 0 {:.9} {:.9}",
                s.t_s,
                s.pose.x_m,
                s.pose.y_m,
                half.sin(),
                half.cos()
            );
        }
        out
    }

    /// Parses TUM text; `file` names it in errors.
    pub fn parse_tum(text: &str, file: &str) -> Result<Self, TumError> {
        let err = |line: usize, message: String| TumError {
            file: file.to_string(),
            line,
            message,
        };
        let mut poses: Vec<Stamped> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.len() != 8 {
                return Err(err(
                    i + 1,
                    format!(
                        "expected 8 fields `t x y z qx qy qz qw`, found {}",
                        fields.len()
                    ),
                ));
            }
            let mut v = [0.0f64; 8];
            for (k, f) in fields.iter().enumerate() {
                v[k] = f
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        err(
                            i + 1,
                            format!("field {} (\"{f}\") is not a finite number", k + 1),
                        )
                    })?;
            }
            let [t, x, y, _z, qx, qy, qz, qw] = v;
            let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(err(i + 1, format!("quaternion norm is {norm:.4}, not 1")));
            }
            if let Some(last) = poses.last()
                && t < last.t_s
            {
                return Err(err(
                    i + 1,
                    format!("time {t} goes backwards (previous {})", last.t_s),
                ));
            }
            let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
            poses.push(Stamped {
                t_s: t,
                pose: Pose2::new(x, y, yaw),
            });
        }
        Ok(Trajectory { poses })
    }

    /// Reads a TUM file.
    pub fn read_tum(path: &Path) -> Result<Self, TumError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| TumError {
            file: file.clone(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        Self::parse_tum(&text, &file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tum_round_trips() {
        let t = Trajectory {
            poses: (0..5)
                .map(|i| Stamped {
                    t_s: 1_700_000_000.0 + i as f64 * 0.025,
                    pose: Pose2::new(i as f64 * 0.1, -0.2, 0.3 * i as f64 - 0.6),
                })
                .collect(),
        };
        let back = Trajectory::parse_tum(&t.to_tum(), "t.tum").expect("valid");
        for (a, b) in t.poses.iter().zip(&back.poses) {
            assert!((a.t_s - b.t_s).abs() < 1e-6);
            assert!((a.pose.x_m - b.pose.x_m).abs() < 1e-6);
            assert!((a.pose.theta_rad - b.pose.theta_rad).abs() < 1e-8);
        }
    }

    #[test]
    fn malformed_lines_name_the_line() {
        let e = Trajectory::parse_tum("# header\n0 1 2 0 0 0 0 1\n1 2 x 0 0 0 0 1\n", "bad.tum")
            .expect_err("bad number");
        assert_eq!(e.line, 3);
        assert!(e.to_string().starts_with("bad.tum:3: field 3"));
        let e = Trajectory::parse_tum("0 1 2 0 0 0 0 1\n1 2 3\n", "bad.tum").expect_err("short");
        assert_eq!(e.line, 2);
        let e = Trajectory::parse_tum("0 1 2 0 0 0 0 2\n", "bad.tum").expect_err("quaternion");
        assert!(e.message.contains("quaternion"));
    }
}
