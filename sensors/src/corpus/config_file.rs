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
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Overrides {
    grid: Option<toml::Value>,
    lidar: Option<toml::Value>,
    sim: Option<toml::Value>,
}

/// Applies the overrides in `path` to `config`; errors name the file, line and field.
pub fn apply_config_file(config: CorpusConfig, path: &Path) -> Result<CorpusConfig, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    apply_config_text(config, &text, &path.display().to_string())
}

/// Applies overrides given as TOML text; `file` names it in errors.
pub fn apply_config_text(
    mut config: CorpusConfig,
    text: &str,
    file: &str,
) -> Result<CorpusConfig, String> {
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
        format!("{file}:{line}: {}", e.message().trim().replace('\n', " "))
    };
    let overrides: Overrides = toml::from_str(text).map_err(|e| at(&e))?;
    // Each table is merged over the preset's values: serialise the preset's section, lay the
    // file's keys over it, and deserialise the result with the section's own validation.
    fn merge<T: serde::Serialize + for<'de> Deserialize<'de>>(
        base: &T,
        over: Option<toml::Value>,
        section: &str,
        file: &str,
    ) -> Result<T, String> {
        let mut merged =
            toml::Value::try_from(base).map_err(|e| format!("{file}: [{section}]: {e}"))?;
        if let Some(over) = over {
            lay_over(&mut merged, over);
        }
        merged.try_into().map_err(|e: toml::de::Error| {
            format!(
                "{file}: [{section}]: {}",
                e.message().trim().replace('\n', " ")
            )
        })
    }
    config.grid = merge(&config.grid, overrides.grid, "grid", file)?;
    config.lidar = merge(&config.lidar, overrides.lidar, "lidar", file)?;
    config.sim = merge(&config.sim, overrides.sim, "sim", file)?;
    config.validate().map_err(|e| format!("{file}: {e}"))?;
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
            .expect_err("typo");
        assert!(e.contains("azimuth_binz"), "{e}");
        let e = apply_config_text(base.clone(), "[grid]\nazimuth_bins = 2\n", "c.toml")
            .expect_err("too few");
        assert!(e.contains("grid.azimuth_bins"), "{e}");
        let e = apply_config_text(base, "[gird]\n", "c.toml").expect_err("section typo");
        assert!(e.starts_with("c.toml:1:") && e.contains("gird"), "{e}");
    }
}
