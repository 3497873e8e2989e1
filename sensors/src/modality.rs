//! The three sensing modalities, by name and by topic.

use crate::record::{TOPIC_LIDAR_HEATMAP, TOPIC_RADAR_HEATMAP, TOPIC_SONAR_HEATMAP};
use serde::{Deserialize, Serialize};

/// A sensor modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    /// Hokuyo UST-20LX, 40 Hz.
    Lidar,
    /// TI IWR1443, 30 Hz.
    Radar,
    /// eRTIS, 10 Hz.
    Sonar,
}

impl Modality {
    /// Every modality.
    pub const ALL: [Modality; 3] = [Modality::Lidar, Modality::Radar, Modality::Sonar];

    /// The name used in topics, frames and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Modality::Lidar => "lidar",
            Modality::Radar => "radar",
            Modality::Sonar => "sonar",
        }
    }

    /// The topic of its heatmaps on the shared grid.
    pub fn heatmap_topic(self) -> &'static str {
        match self {
            Modality::Lidar => TOPIC_LIDAR_HEATMAP,
            Modality::Radar => TOPIC_RADAR_HEATMAP,
            Modality::Sonar => TOPIC_SONAR_HEATMAP,
        }
    }
}

impl std::str::FromStr for Modality {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Modality::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| sim::field::UnknownName {
                what: "modality",
                name: s.to_string(),
                known: "known: lidar, radar, sonar",
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_an_unknown_one_is_named() {
        for m in Modality::ALL {
            assert_eq!(m.name().parse::<Modality>(), Ok(m));
            assert!(m.heatmap_topic().starts_with(&format!("/{}/", m.name())));
        }
        let err = "lidra".parse::<Modality>().expect_err("an error");
        assert_eq!(err.name, "lidra");
        assert!(err.to_string().contains("lidar, radar, sonar"), "{err}");
    }
}
