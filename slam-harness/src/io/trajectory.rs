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
    /// Time, nanoseconds (since the Unix epoch for corpora and logs).
    pub t_ns: i64,
    /// The pose.
    pub pose: Pose2,
}

impl Stamped {
    /// The time in seconds.
    pub fn t_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }
}

/// `t_ns` as decimal seconds with all nine digits (the TUM time column).
pub fn seconds_text(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let abs = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", abs / 1_000_000_000, abs % 1_000_000_000)
}

/// Seconds as nanoseconds: plain decimals (`1305031102.175304`, `-0.5`, `12`) exactly, digits
/// past the ninth rounded; other forms (`1.3e9`) through `f64`, so to about 0.1 µs at 1e9 s.
/// `None` if not a finite number, or beyond ±2^63 ns (±292 years).
pub fn parse_seconds_ns(text: &str) -> Option<i64> {
    let (negative, digits) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text.strip_prefix('+').unwrap_or(text)),
    };
    let (int, frac) = digits.split_once('.').unwrap_or((digits, ""));
    let plain = !(int.is_empty() && frac.is_empty())
        && int.bytes().all(|b| b.is_ascii_digit())
        && frac.bytes().all(|b| b.is_ascii_digit());
    if !plain {
        let s: f64 = text.parse().ok().filter(|x: &f64| x.is_finite())?;
        let ns = (s * 1e9).round();
        return (ns.abs() < 9.2e18).then_some(ns as i64);
    }
    let whole: i64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    let mut nanos: i64 = 0;
    for b in frac.bytes().chain(std::iter::repeat(b'0')).take(9) {
        nanos = nanos * 10 + i64::from(b - b'0');
    }
    // Round on the tenth digit.
    if frac.as_bytes().get(9).is_some_and(|&b| b >= b'5') {
        nanos += 1;
    }
    let ns = whole.checked_mul(1_000_000_000)?.checked_add(nanos)?;
    Some(if negative { -ns } else { ns })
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
                "{} {:.6} {:.6} 0 0 0 {:.9} {:.9}",
                seconds_text(s.t_ns),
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
            let t_ns = parse_seconds_ns(fields[0]).ok_or_else(|| {
                err(
                    i + 1,
                    format!(
                        "field 1 (\"{}\") is not a finite time in seconds",
                        fields[0]
                    ),
                )
            })?;
            let mut v = [0.0f64; 8];
            for (k, f) in fields.iter().enumerate().skip(1) {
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
            let [_, x, y, _z, qx, qy, qz, qw] = v;
            let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(err(i + 1, format!("quaternion norm is {norm:.4}, not 1")));
            }
            if let Some(last) = poses.last()
                && t_ns < last.t_ns
            {
                return Err(err(
                    i + 1,
                    format!(
                        "time {} goes backwards (previous {})",
                        fields[0],
                        seconds_text(last.t_ns)
                    ),
                ));
            }
            let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
            poses.push(Stamped {
                t_ns,
                pose: Pose2::new(x, y, yaw),
            });
        }
        Ok(Trajectory { poses })
    }

    /// Reads a TUM file.
    pub fn read_tum(path: &Path) -> Result<Self, TumError> {
        let file = path.display().to_string();
        let text = sim::files::read_text(path).map_err(|e| TumError {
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
                    t_ns: 1_700_000_000_123_456_789 + i * 25_000_001,
                    pose: Pose2::new(i as f64 * 0.1, -0.2, 0.3 * i as f64 - 0.6),
                })
                .collect(),
        };
        let back = Trajectory::parse_tum(&t.to_tum(), "t.tum").expect("valid");
        for (a, b) in t.poses.iter().zip(&back.poses) {
            // Times survive to the nanosecond (an f64 of seconds keeps ~0.2 µs at 1.7e9 s).
            assert_eq!(a.t_ns, b.t_ns);
            assert!((a.pose.x_m - b.pose.x_m).abs() < 1e-6);
            assert!((a.pose.theta_rad - b.pose.theta_rad).abs() < 1e-8);
        }
    }

    #[test]
    fn seconds_parse_exactly_to_the_nanosecond() {
        assert_eq!(
            parse_seconds_ns("1305031102.175304"),
            Some(1_305_031_102_175_304_000)
        );
        assert_eq!(parse_seconds_ns("12"), Some(12_000_000_000));
        assert_eq!(parse_seconds_ns("-0.5"), Some(-500_000_000));
        assert_eq!(parse_seconds_ns(".25"), Some(250_000_000));
        assert_eq!(parse_seconds_ns("0.0000000015"), Some(2));
        assert_eq!(parse_seconds_ns("1.5e3"), Some(1_500_000_000_000));
        assert_eq!(parse_seconds_ns("x"), None);
        assert_eq!(parse_seconds_ns("."), None);
        assert_eq!(parse_seconds_ns("inf"), None);
        assert_eq!(
            seconds_text(1_305_031_102_000_000_005),
            "1305031102.000000005"
        );
        assert_eq!(seconds_text(-500_000_000), "-0.500000000");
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
