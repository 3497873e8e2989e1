//! Surface materials and their per-modality properties.
//!
//! Every obstacle in a world names a material. The built-in table below covers the surfaces
//! of indoor scenes; world files may add materials or override built-in ones by name.
//!
//! Sources of the defaults:
//! - LiDAR (905 nm) diffuse reflectances are typical values for the surfaces named (white
//!   paint ≈ 0.8, bare concrete ≈ 0.35, black foam ≈ 0.02). They are modelling choices, not
//!   measurements; what matters for the UST-20LX model is their ratio to the 10 %
//!   reflectance at which the detection threshold is set (see `sensors::lidar`).
//! - Radar reflectances are |Γ| at 79 GHz from ITU-R P.2040 Table 3 permittivities
//!   (`shared/reference/sensor-reference.md` §5.1): concrete 0.39, plasterboard 0.25,
//!   wood 0.17, glass 0.43, metal 1.0. Brick, fabric, plastic and people are estimates.
//! - Sonar reflectances: every hard surface reflects > 99.9 % of the pressure at 20–80 kHz
//!   (impedance mismatch with air, sensor-reference §5.2); porous fabric and foam absorb.
//!   Lobe widths encode roughness relative to the 8.6 mm wavelength at 40 kHz.

use serde::{Deserialize, Serialize};

/// Index of a material in a [`MaterialTable`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct MaterialId(pub u16);

/// What a 905 nm laser sees of a surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarProperties {
    /// Lambertian diffuse reflectance at 905 nm, in [0, 1]. (default: 0.5)
    pub reflectivity: f64,
    /// Fraction of beams that pass through the surface, in [0, 1]; clear glass is 1.
    /// (default: 0.0)
    #[serde(default)]
    pub transparency: f64,
}

/// What a 77 GHz radar sees of a surface (used by the radar model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadarProperties {
    /// Normal-incidence amplitude reflection coefficient |Γ|, in [0, 1]. (default: 0.3)
    pub reflectance: f64,
    /// Angular width (1σ) of the backscatter lobe around the specular direction, degrees;
    /// wider means rougher and more diffuse. (default: 10)
    pub lobe_width_deg: f64,
}

/// What a 20–80 kHz in-air sonar sees of a surface (used by the sonar model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarProperties {
    /// Pressure reflection coefficient, in [0, 1]. (default: 1.0)
    pub reflectance: f64,
    /// Angular width (1σ) of the specular lobe around the mirror direction, degrees.
    /// (default: 5)
    pub lobe_width_deg: f64,
}

/// A named surface material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Unique name, referenced by obstacles in world files.
    pub name: String,
    /// LiDAR properties.
    pub lidar: LidarProperties,
    /// Radar properties.
    pub radar: RadarProperties,
    /// Sonar properties.
    pub sonar: SonarProperties,
}

impl Default for LidarProperties {
    fn default() -> Self {
        LidarProperties {
            reflectivity: 0.5,
            transparency: 0.0,
        }
    }
}

impl Default for RadarProperties {
    fn default() -> Self {
        RadarProperties {
            reflectance: 0.3,
            lobe_width_deg: 10.0,
        }
    }
}

impl Default for SonarProperties {
    fn default() -> Self {
        SonarProperties {
            reflectance: 1.0,
            lobe_width_deg: 5.0,
        }
    }
}

/// An ordered table of materials; ids are positions in the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialTable {
    materials: Vec<Material>,
}

/// (name, lidar reflectivity, lidar transparency, radar |Γ|, radar lobe °, sonar R, sonar lobe °)
type Row = (&'static str, f64, f64, f64, f64, f64, f64);

const BUILTIN: &[Row] = &[
    ("concrete", 0.35, 0.0, 0.39, 15.0, 1.0, 7.0),
    ("drywall", 0.80, 0.0, 0.25, 10.0, 1.0, 5.0),
    ("brick", 0.30, 0.0, 0.33, 20.0, 1.0, 12.0),
    ("wood", 0.45, 0.0, 0.17, 12.0, 1.0, 5.0),
    ("metal", 0.55, 0.0, 1.00, 3.0, 1.0, 3.0),
    ("glass", 0.05, 1.0, 0.43, 2.0, 1.0, 3.0),
    ("plastic", 0.60, 0.0, 0.15, 10.0, 1.0, 6.0),
    ("fabric", 0.50, 0.0, 0.05, 25.0, 0.3, 15.0),
    ("absorber", 0.02, 0.0, 0.10, 25.0, 0.1, 20.0),
    ("person", 0.40, 0.0, 0.60, 30.0, 0.5, 20.0),
];

impl Default for MaterialTable {
    fn default() -> Self {
        Self::builtin()
    }
}

impl MaterialTable {
    /// The built-in materials (see the module docs for their sources).
    pub fn builtin() -> Self {
        let materials = BUILTIN
            .iter()
            .map(
                |&(name, refl, transp, gamma, rlobe, srefl, slobe)| Material {
                    name: name.to_string(),
                    lidar: LidarProperties {
                        reflectivity: refl,
                        transparency: transp,
                    },
                    radar: RadarProperties {
                        reflectance: gamma,
                        lobe_width_deg: rlobe,
                    },
                    sonar: SonarProperties {
                        reflectance: srefl,
                        lobe_width_deg: slobe,
                    },
                },
            )
            .collect();
        MaterialTable { materials }
    }

    /// Adds a material, replacing a built-in one of the same name. Returns its id.
    pub fn insert(&mut self, material: Material) -> MaterialId {
        if let Some(id) = self.id(&material.name) {
            self.materials[id.0 as usize] = material;
            id
        } else {
            self.materials.push(material);
            MaterialId((self.materials.len() - 1) as u16)
        }
    }

    /// The id of the material with this name.
    pub fn id(&self, name: &str) -> Option<MaterialId> {
        self.materials
            .iter()
            .position(|m| m.name == name)
            .map(|i| MaterialId(i as u16))
    }

    /// The material with this id.
    ///
    /// Ids come from this table, so an unknown id is a programming error.
    pub fn get(&self, id: MaterialId) -> &Material {
        &self.materials[id.0 as usize]
    }

    /// All materials in id order.
    pub fn iter(&self) -> impl Iterator<Item = (MaterialId, &Material)> {
        self.materials
            .iter()
            .enumerate()
            .map(|(i, m)| (MaterialId(i as u16), m))
    }

    /// The names of all materials, in id order.
    pub fn names(&self) -> Vec<&str> {
        self.materials.iter().map(|m| m.name.as_str()).collect()
    }

    /// The number of materials.
    pub fn len(&self) -> usize {
        self.materials.len()
    }

    /// Whether the table is empty (never true for a table built from [`Self::builtin`]).
    pub fn is_empty(&self) -> bool {
        self.materials.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_glass_is_lidar_transparent_and_radar_reflective() {
        let table = MaterialTable::builtin();
        let glass = table.get(table.id("glass").expect("glass is built in"));
        assert_eq!(glass.lidar.transparency, 1.0);
        assert!(glass.radar.reflectance > 0.4);
    }

    #[test]
    fn insert_overrides_by_name_and_appends_new() {
        let mut table = MaterialTable::builtin();
        let n = table.len();
        let mut wood = table.get(table.id("wood").expect("wood")).clone();
        wood.lidar.reflectivity = 0.9;
        let id = table.insert(wood);
        assert_eq!(table.len(), n);
        assert_eq!(table.get(id).lidar.reflectivity, 0.9);
        let mut new = table.get(id).clone();
        new.name = "oak".into();
        let oak = table.insert(new);
        assert_eq!(oak, MaterialId(n as u16));
    }
}
