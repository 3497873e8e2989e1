//! The ROS map_server format: a YAML file of metadata beside a PGM or PNG image.
//!
//! ```yaml
//! image: map.pgm              # relative to the YAML file
//! resolution: 0.05            # metres per pixel
//! origin: [-15.7, -34.85, 0.0] # pose of the lower-left pixel: x, y (m), yaw (rad)
//! negate: 0                   # 1: white is occupied
//! occupied_thresh: 0.65       # occupancy above which a pixel is occupied
//! free_thresh: 0.196          # occupancy below which a pixel is free
//! mode: trinary               # optional; trinary, scale and raw classify alike here
//! ```
//!
//! Occupancy of a pixel of grey value `v` (0–255, the mean of its colour channels) is
//! `(255 − v) / 255`, or `v / 255` with `negate: 1` (map_server's `image_loader`); in `raw`
//! mode `v / 100` is the probability as `nav_msgs/OccupancyGrid` stores it. What lies between
//! the thresholds is unknown.

use super::{Cell, MAX_MAP_CELLS, OccupancyMap};
use crate::world_file::WorldFileError;
use glam::DVec2;
use std::path::{Path, PathBuf};

/// The fields of a map_server YAML file.
#[derive(Debug, Clone, PartialEq)]
pub struct MapYaml {
    /// The image, resolved against the YAML file's folder.
    pub image: PathBuf,
    /// Metres per pixel.
    pub resolution_m: f64,
    /// World position of the lower-left pixel's corner, metres.
    pub origin_m: DVec2,
    /// Rotation of the map about its origin, radians.
    pub yaw_rad: f64,
    /// White is occupied.
    pub negate: bool,
    /// Occupancy above which a pixel is occupied.
    pub occupied_thresh: f64,
    /// Occupancy below which a pixel is free.
    pub free_thresh: f64,
    /// Pixel values are occupancy percentages (`mode: raw`).
    pub raw: bool,
}

fn fail(file: &Path, line: usize, field: &str, message: impl Into<String>) -> WorldFileError {
    WorldFileError {
        file: file.display().to_string(),
        line,
        field: field.to_string(),
        message: message.into(),
    }
}

/// Parses map_server YAML (`key: value` lines; `#` comments); `path` names it in errors and
/// anchors a relative image path.
pub fn parse_map_yaml(text: &str, path: &Path) -> Result<MapYaml, WorldFileError> {
    let mut image = None;
    let mut resolution_m = None;
    let mut origin = None;
    let mut negate = false;
    let mut occupied_thresh = 0.65;
    let mut free_thresh = 0.196;
    let mut raw = false;
    let mut thresholds_line = 0;
    for (k, line) in text.lines().enumerate() {
        let n = k + 1;
        let line = line.split_once('#').map_or(line, |(l, _)| l).trim();
        if line.is_empty() || line == "---" {
            continue;
        }
        let Some((key, value)) = line.split_once(':') else {
            return Err(fail(path, n, "(line)", "expected `key: value`"));
        };
        let (key, value) = (key.trim(), value.trim().trim_matches(['"', '\'']));
        let number = |v: &str| -> Result<f64, WorldFileError> {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| fail(path, n, key, format!("expected a number, got \"{v}\"")))
        };
        match key {
            "image" if value.is_empty() => return Err(fail(path, n, key, "empty image path")),
            "image" => image = Some(value.to_string()),
            "resolution" => {
                let r = number(value)?;
                if r <= 0.0 {
                    return Err(fail(path, n, key, format!("must be positive, got {r}")));
                }
                resolution_m = Some(r);
            }
            "origin" => {
                let inner = value
                    .strip_prefix('[')
                    .and_then(|v| v.strip_suffix(']'))
                    .ok_or_else(|| fail(path, n, key, "expected [x, y, yaw]"))?;
                let parts = inner
                    .split(',')
                    .map(number)
                    .collect::<Result<Vec<_>, _>>()?;
                let [x, y, yaw] = parts[..] else {
                    return Err(fail(path, n, key, "expected [x, y, yaw]"));
                };
                origin = Some((DVec2::new(x, y), yaw));
            }
            "negate" => {
                negate = match value {
                    "0" | "false" => false,
                    "1" | "true" => true,
                    _ => return Err(fail(path, n, key, format!("expected 0 or 1, got {value}"))),
                }
            }
            "occupied_thresh" | "free_thresh" => {
                let t = number(value)?;
                if !(0.0..=1.0).contains(&t) {
                    return Err(fail(path, n, key, format!("must be in [0, 1], got {t}")));
                }
                if key == "free_thresh" {
                    free_thresh = t;
                } else {
                    occupied_thresh = t;
                }
                thresholds_line = n;
            }
            "mode" => {
                raw = match value {
                    "trinary" | "scale" => false,
                    "raw" => true,
                    _ => {
                        return Err(fail(
                            path,
                            n,
                            key,
                            format!("must be trinary, scale or raw, got {value}"),
                        ));
                    }
                }
            }
            // Fields map_server ignores or later versions add: harmless here.
            _ => {}
        }
    }
    if free_thresh >= occupied_thresh {
        return Err(fail(
            path,
            thresholds_line,
            "free_thresh",
            format!("must be below occupied_thresh ({free_thresh} >= {occupied_thresh})"),
        ));
    }
    let image = image.ok_or_else(|| fail(path, 0, "image", "missing"))?;
    let resolution_m = resolution_m.ok_or_else(|| fail(path, 0, "resolution", "missing"))?;
    let (origin_m, yaw_rad) = origin.ok_or_else(|| fail(path, 0, "origin", "missing"))?;
    Ok(MapYaml {
        image: path.parent().unwrap_or(Path::new("")).join(image),
        resolution_m,
        origin_m,
        yaw_rad,
        negate,
        occupied_thresh,
        free_thresh,
        raw,
    })
}

/// A grey image, row 0 at the top as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct GreyImage {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey values 0–255, row-major from the top-left.
    pub pixels: Vec<u8>,
}

/// Reads a PGM (P2 or P5, 8 or 16 bit) or PNG image as grey values.
pub fn read_grey_image(path: &Path) -> Result<GreyImage, WorldFileError> {
    let bytes = crate::files::read_bytes(path)
        .map_err(|e| fail(path, 0, "(image)", format!("cannot read: {e}")))?;
    decode_grey_image(&bytes, path)
}

/// [`read_grey_image`] of a file's bytes; `path` names it in errors.
pub fn decode_grey_image(bytes: &[u8], path: &Path) -> Result<GreyImage, WorldFileError> {
    if bytes.starts_with(b"\x89PNG") {
        png_grey(bytes, path)
    } else if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        pgm_grey(bytes, path)
    } else {
        Err(fail(path, 0, "(image)", "not a PGM (P2/P5) or PNG image"))
    }
}

fn check_size(width: usize, height: usize, path: &Path) -> Result<(), WorldFileError> {
    if width == 0 || height == 0 {
        return Err(fail(path, 0, "(image)", "the image is empty"));
    }
    if width.saturating_mul(height) > MAX_MAP_CELLS {
        return Err(fail(
            path,
            0,
            "(image)",
            format!("{width} × {height} pixels is more than the {MAX_MAP_CELLS} a map may have"),
        ));
    }
    Ok(())
}

fn png_grey(bytes: &[u8], path: &Path) -> Result<GreyImage, WorldFileError> {
    let pixmap = tiny_skia::Pixmap::decode_png(bytes)
        .map_err(|e| fail(path, 0, "(image)", format!("bad PNG: {e}")))?;
    let (width, height) = (pixmap.width() as usize, pixmap.height() as usize);
    check_size(width, height, path)?;
    let pixels = pixmap
        .pixels()
        .iter()
        .map(|p| {
            let c = p.demultiply();
            ((c.red() as u16 + c.green() as u16 + c.blue() as u16) / 3) as u8
        })
        .collect();
    Ok(GreyImage {
        width,
        height,
        pixels,
    })
}

fn pgm_grey(bytes: &[u8], path: &Path) -> Result<GreyImage, WorldFileError> {
    let binary = bytes[1] == b'5';
    // Header: magic, width, height, maxval, separated by whitespace and `#` comments.
    let mut at = 2;
    let mut field = || -> Result<usize, WorldFileError> {
        loop {
            match bytes.get(at) {
                Some(b'#') => {
                    while bytes.get(at).is_some_and(|&b| b != b'\n') {
                        at += 1;
                    }
                }
                Some(b) if b.is_ascii_whitespace() => at += 1,
                _ => break,
            }
        }
        let start = at;
        while bytes.get(at).is_some_and(u8::is_ascii_digit) {
            at += 1;
        }
        std::str::from_utf8(&bytes[start..at])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| fail(path, 0, "(image)", "bad PGM header"))
    };
    let (width, height, maxval) = (field()?, field()?, field()?);
    check_size(width, height, path)?;
    if !(1..=65535).contains(&maxval) {
        return Err(fail(
            path,
            0,
            "(image)",
            format!("PGM maxval {maxval} not in 1..=65535"),
        ));
    }
    let n = width * height;
    let scale = |v: usize| (v.min(maxval) * 255 + maxval / 2) / maxval;
    let values: Vec<usize> = if binary {
        // Exactly one whitespace byte separates the header from the raster.
        let raster = bytes.get(at + 1..).unwrap_or(&[]);
        let wide = maxval > 255;
        let need = if wide { 2 * n } else { n };
        if raster.len() < need {
            return Err(fail(
                path,
                0,
                "(image)",
                format!("truncated PGM: {} of {need} raster bytes", raster.len()),
            ));
        }
        if wide {
            raster[..need]
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]) as usize)
                .collect()
        } else {
            raster[..n].iter().map(|&b| b as usize).collect()
        }
    } else {
        let text = std::str::from_utf8(&bytes[at..])
            .map_err(|_| fail(path, 0, "(image)", "P2 raster is not text"))?;
        let values: Vec<usize> = text
            .split_ascii_whitespace()
            .take(n)
            .map(|t| t.parse())
            .collect::<Result<_, _>>()
            .map_err(|_| fail(path, 0, "(image)", "P2 raster holds a non-number"))?;
        if values.len() < n {
            return Err(fail(
                path,
                0,
                "(image)",
                format!("truncated PGM: {} of {n} values", values.len()),
            ));
        }
        values
    };
    Ok(GreyImage {
        width,
        height,
        pixels: values.into_iter().map(|v| scale(v) as u8).collect(),
    })
}

/// Reads a map_server YAML file and its image.
pub fn read_map(yaml_path: &Path) -> Result<OccupancyMap, WorldFileError> {
    let text = crate::files::read_text(yaml_path)
        .map_err(|e| fail(yaml_path, 0, "(file)", format!("cannot read: {e}")))?;
    let yaml = parse_map_yaml(&text, yaml_path)?;
    // An image that cannot be read is the YAML's error; one that is malformed, the image's.
    let line = text
        .lines()
        .position(|l| l.trim_start().starts_with("image"))
        .map_or(0, |k| k + 1);
    let bytes = crate::files::read_bytes(&yaml.image).map_err(|e| {
        let shown = yaml.image.display();
        fail(
            yaml_path,
            line,
            "image",
            format!("{shown}: cannot read: {e}"),
        )
    })?;
    let image = decode_grey_image(&bytes, &yaml.image)?;
    Ok(classify(&yaml, &image))
}

/// The cells of `image` under `yaml`'s thresholds, row 0 at the bottom (+y up).
pub fn classify(yaml: &MapYaml, image: &GreyImage) -> OccupancyMap {
    let mut cells = Vec::with_capacity(image.pixels.len());
    for row in (0..image.height).rev() {
        for &v in &image.pixels[row * image.width..(row + 1) * image.width] {
            let p = if yaml.raw {
                v as f64 / 100.0
            } else if yaml.negate {
                v as f64 / 255.0
            } else {
                (255 - v) as f64 / 255.0
            };
            cells.push(if p > yaml.occupied_thresh {
                Cell::Occupied
            } else if p < yaml.free_thresh {
                Cell::Free
            } else {
                Cell::Unknown
            });
        }
    }
    OccupancyMap {
        width: image.width,
        height: image.height,
        resolution_m: yaml.resolution_m,
        origin_m: yaml.origin_m,
        yaw_rad: yaml.yaw_rad,
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_fields_parse_and_bad_ones_name_their_line() {
        let p = Path::new("maps/lab.yaml");
        let y = parse_map_yaml(
            "image: lab.pgm\nresolution: 0.05 # m\norigin: [-1.5, 2, 0.1]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.196\n",
            p,
        )
        .expect("valid");
        assert_eq!(y.image, Path::new("maps/lab.pgm"));
        assert_eq!((y.resolution_m, y.yaw_rad), (0.05, 0.1));
        assert_eq!(y.origin_m, DVec2::new(-1.5, 2.0));
        let err = |text: &str| parse_map_yaml(text, p).expect_err("invalid").to_string();
        assert_eq!(
            err("image: a.pgm\nresolution: -1\norigin: [0, 0, 0]\n"),
            "maps/lab.yaml:2: resolution: must be positive, got -1"
        );
        assert_eq!(
            err("image: a.pgm\nresolution: 0.05\norigin: [0, 0]\n"),
            "maps/lab.yaml:3: origin: expected [x, y, yaw]"
        );
        assert_eq!(
            err("image: a.pgm\norigin: [0, 0, 0]\n"),
            "maps/lab.yaml: resolution: missing"
        );
        assert!(
            err("image: a.pgm\nresolution: 1\norigin: [0,0,0]\nfree_thresh: 0.7\n")
                .starts_with("maps/lab.yaml:4: free_thresh: must be below")
        );
    }

    #[test]
    fn pgm_and_png_read_alike_and_classify_bottom_row_first() {
        let dir = std::env::temp_dir().join(format!("bindsim-pgm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        // 3 × 2: top row black, white, grey; bottom row white, black, white.
        let top_then_bottom = [0u8, 254, 205, 254, 0, 254];
        let p5 = dir.join("a.pgm");
        let mut bytes = b"P5\n# made by a test\n3 2\n255\n".to_vec();
        bytes.extend_from_slice(&top_then_bottom);
        std::fs::write(&p5, &bytes).expect("write");
        let p2 = dir.join("b.pgm");
        std::fs::write(&p2, "P2 3 2 255\n0 254 205\n254 0 254\n").expect("write");
        let mut png = tiny_skia::Pixmap::new(3, 2).expect("pixmap");
        for (i, &v) in top_then_bottom.iter().enumerate() {
            png.pixels_mut()[i] = tiny_skia::ColorU8::from_rgba(v, v, v, 255).premultiply();
        }
        let png_path = dir.join("c.png");
        std::fs::write(&png_path, png.encode_png().expect("encode")).expect("write");
        let images: Vec<GreyImage> = [&p5, &p2, &png_path]
            .map(|p| read_grey_image(p).expect("readable"))
            .into();
        assert!(images.iter().all(|i| i.pixels == top_then_bottom));
        let yaml = parse_map_yaml("image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", &p5)
            .expect("valid");
        let map = classify(&yaml, &images[0]);
        use Cell::*;
        assert_eq!(
            map.cells,
            [Free, Occupied, Free, Occupied, Free, Unknown],
            "row 0 is the image's bottom row"
        );
        std::fs::write(&p5, b"P5\n3 2\n255\n\x00\x01").expect("write");
        let e = read_grey_image(&p5).expect_err("truncated").to_string();
        assert!(e.contains("a.pgm: (image): truncated PGM: 2 of 6"), "{e}");
        std::fs::write(&p5, b"P5\n100000 100000\n255\n").expect("write");
        let e = read_grey_image(&p5).expect_err("huge").to_string();
        assert!(e.contains("more than the"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
