//! `--config FILE.toml`: overrides of a preset's grid, LiDAR and simulator settings.
//!
//! ```toml
//! [grid]               # any subset of the fields; the rest keep the preset's values
//! azimuth_bins = 96
//! range_bins = 96
//!
//! [lidar]
//! range_sigma_m = 0.02
//!
//! [sim.odometry]
//! slip_sigma = 0.02
//! ```

use super::config::CorpusConfig;
use serde::Deserialize;
use sim::field::FieldError;
use std::path::{Path, PathBuf};

/// Why a config file cannot be applied; one line naming the file (and line or section).
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file cannot be read.
    #[error("{}: cannot read", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The TOML does not parse, or names an unknown table.
    #[error("{file}:{line}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line (0: unknown).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A table's keys do not fit its settings.
    #[error("{file}: [{section}]: {message}")]
    Section {
        /// The file.
        file: String,
        /// The table (`grid`, `lidar`, `sim`).
        section: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The settings it gives are out of range.
    #[error("{file}")]
    Invalid {
        /// The file.
        file: String,
        /// Which setting, and why.
        #[source]
        source: FieldError,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Overrides {
    grid: Option<toml::Value>,
    lidar: Option<toml::Value>,
    sim: Option<toml::Value>,
}

/// Applies the overrides in `path` to `config`; errors name the file, line and field.
pub fn apply_config_file(
    config: CorpusConfig,
    path: &Path,
) -> Result<CorpusConfig, ConfigFileError> {
    let text = sim::files::read_text(path).map_err(|source| ConfigFileError::Read {
        path: path.into(),
        source,
    })?;
    apply_config_text(config, &text, &path.display().to_string())
}

/// Applies overrides given as TOML text; `file` names it in errors.
pub fn apply_config_text(
    mut config: CorpusConfig,
    text: &str,
    file: &str,
) -> Result<CorpusConfig, ConfigFileError> {
    let at = |e: &toml::de::Error| {
        let line = e
            .span()
            .map(|s| {
                text.as_bytes()[..s.start.min(text.len())]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
                    + 1
            })
            .unwrap_or(0);
        ConfigFileError::Syntax {
            file: file.to_string(),
            line,
            message: e.message().trim().replace('\n', " "),
        }
    };
    let overrides: Overrides = toml::from_str(text).map_err(|e| at(&e))?;
    // Each table is merged over the preset's values: serialise the preset's section, lay the
    // file's keys over it, and deserialise the result with the section's own validation.
    fn merge<T: serde::Serialize + for<'de> Deserialize<'de>>(
        base: &T,
        over: Option<toml::Value>,
        section: &'static str,
        file: &str,
    ) -> Result<T, ConfigFileError> {
        let fail = |message: String| ConfigFileError::Section {
            file: file.to_string(),
            section,
            message,
        };
        let mut merged = toml::Value::try_from(base).map_err(|e| fail(e.to_string()))?;
        if let Some(over) = over {
            lay_over(&mut merged, over);
        }
        merged
            .try_into()
            .map_err(|e: toml::de::Error| fail(e.message().trim().replace('\n', " ")))
    }
    config.grid = merge(&config.grid, overrides.grid, "grid", file)?;
    config.lidar = merge(&config.lidar, overrides.lidar, "lidar", file)?;
    config.sim = merge(&config.sim, overrides.sim, "sim", file)?;
    config
        .validate()
        .map_err(|source| ConfigFileError::Invalid {
            file: file.to_string(),
            source,
        })?;
    Ok(config)
}

fn lay_over(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_table() && v.is_table() => lay_over(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_change_only_what_they_name() {
        let base = CorpusConfig::preset("quick", 0).expect("known");
        let c = apply_config_text(
            base.clone(),
            "[grid]\nazimuth_bins = 96\n[sim.odometry]\nslip_sigma = 0.05\n",
            "c.toml",
        )
        .expect("valid");
        assert_eq!(c.grid.azimuth_bins, 96);
        assert_eq!(c.grid.range_bins, base.grid.range_bins);
        assert_eq!(c.sim.odometry.slip_sigma, 0.05);
        assert_eq!(c.lidar, base.lidar);
    }

    #[test]
    fn unknown_and_invalid_fields_are_named() {
        let base = CorpusConfig::preset("quick", 0).expect("known");
        let e = apply_config_text(base.clone(), "[grid]\nazimuth_binz = 96\n", "c.toml")
            .expect_err("typo")
            .to_string();
        assert!(e.contains("azimuth_binz"), "{e}");
        let e = apply_config_text(base.clone(), "[grid]\nazimuth_bins = 2\n", "c.toml")
            .expect_err("too few");
        assert!(
            matches!(&e, ConfigFileError::Invalid { source, .. } if source.field == "grid.azimuth_bins"),
            "{e}"
        );
        let e = apply_config_text(base, "[gird]\n", "c.toml")
            .expect_err("section typo")
            .to_string();
        assert!(e.starts_with("c.toml:1:") && e.contains("gird"), "{e}");
    }
}
