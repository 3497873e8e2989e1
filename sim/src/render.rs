//! Drawing worlds and paths into images (tiny-skia), for `bindsim worlds render` and plots.
//!
//! [`Canvas`] maps world metres to pixels (y up in the world, down in the image) and draws
//! filled shapes and polylines; [`render_world`] draws a world with the robot's route and,
//! optionally, a driven path. Encoding to PNG returns bytes; writing them is the caller's I/O.

use crate::controller::WAYPOINT_TOLERANCE_M;
use crate::geometry::rectangle_corners;
use crate::world::{Shape, Trajectory, World};
use glam::DVec2;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

/// An RGBA colour.
pub type Rgba = [u8; 4];

/// A raster canvas over a rectangle of the world.
#[derive(Debug)]
pub struct Canvas {
    pixmap: Pixmap,
    lo: DVec2,
    px_per_m: f64,
}

impl Canvas {
    /// A white canvas covering `lo..hi` (metres) plus `margin_m`, at `px_per_m`.
    ///
    /// The size is capped at 4096 px per side by lowering the resolution.
    pub fn new(lo: DVec2, hi: DVec2, margin_m: f64, px_per_m: f64) -> Self {
        let lo = lo - margin_m;
        let hi = hi + margin_m;
        let extent = (hi - lo).max(DVec2::splat(0.1));
        let px_per_m = px_per_m.min(4096.0 / extent.x).min(4096.0 / extent.y);
        let w = (extent.x * px_per_m).ceil().max(1.0) as u32;
        let h = (extent.y * px_per_m).ceil().max(1.0) as u32;
        let mut pixmap = Pixmap::new(w, h).unwrap_or_else(|| unreachable!("size is 1..=4096"));
        pixmap.fill(Color::WHITE);
        Canvas {
            pixmap,
            lo: DVec2::new(lo.x, hi.y),
            px_per_m,
        }
    }

    fn px(&self, p: DVec2) -> (f32, f32) {
        (
            ((p.x - self.lo.x) * self.px_per_m) as f32,
            ((self.lo.y - p.y) * self.px_per_m) as f32,
        )
    }

    fn paint(color: Rgba) -> Paint<'static> {
        let mut paint = Paint::default();
        paint.set_color_rgba8(color[0], color[1], color[2], color[3]);
        paint.anti_alias = true;
        paint
    }

    /// Fills the closed polygon.
    pub fn fill_polygon(&mut self, points: &[DVec2], color: Rgba) {
        let mut pb = PathBuilder::new();
        for (i, &p) in points.iter().enumerate() {
            let (x, y) = self.px(p);
            if i == 0 {
                pb.move_to(x, y)
            } else {
                pb.line_to(x, y)
            }
        }
        pb.close();
        if let Some(path) = pb.finish() {
            self.pixmap.fill_path(
                &path,
                &Self::paint(color),
                FillRule::EvenOdd,
                Transform::identity(),
                None,
            );
        }
    }

    /// Paints the axis-aligned box `lo..hi` (metres) in opaque `color`: every pixel whose
    /// centre lies inside it, without anti-aliasing, so a grid's cells tile without seams
    /// and a map of a million cells costs what copying its pixels does.
    pub fn fill_box(&mut self, lo: DVec2, hi: DVec2, color: Rgba) {
        let (x0, y1) = self.px(lo);
        let (x1, y0) = self.px(hi);
        let (w, h) = (self.pixmap.width() as i64, self.pixmap.height() as i64);
        // Pixel i covers [i, i + 1): its centre is inside [a, b) when ⌈a − ½⌉ ≤ i < ⌈b − ½⌉.
        let span = |a: f32, b: f32, n: i64| {
            let first = ((a - 0.5).ceil() as i64).clamp(0, n);
            let end = ((b - 0.5).ceil() as i64).clamp(0, n);
            first..end.max(first)
        };
        let Some(pixel) =
            tiny_skia::PremultipliedColorU8::from_rgba(color[0], color[1], color[2], 255)
        else {
            return;
        };
        let xs = span(x0, x1, w);
        let pixels = self.pixmap.pixels_mut();
        for y in span(y0, y1, h) {
            let row = (y * w) as usize;
            pixels[row + xs.start as usize..row + xs.end as usize].fill(pixel);
        }
    }

    /// Fills a disc of radius `radius_m`.
    pub fn fill_circle(&mut self, center: DVec2, radius_m: f64, color: Rgba) {
        let (x, y) = self.px(center);
        let r = (radius_m * self.px_per_m).max(0.75) as f32;
        if let Some(path) = PathBuilder::from_circle(x, y, r) {
            self.pixmap.fill_path(
                &path,
                &Self::paint(color),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }

    /// Strokes a polyline `width_m` wide (at least one pixel).
    pub fn polyline(&mut self, points: &[DVec2], width_m: f64, color: Rgba) {
        if points.len() < 2 {
            return;
        }
        let mut pb = PathBuilder::new();
        for (i, &p) in points.iter().enumerate() {
            let (x, y) = self.px(p);
            if i == 0 {
                pb.move_to(x, y)
            } else {
                pb.line_to(x, y)
            }
        }
        if let Some(path) = pb.finish() {
            let stroke = Stroke {
                width: (width_m * self.px_per_m).max(1.0) as f32,
                line_cap: tiny_skia::LineCap::Square,
                ..Stroke::default()
            };
            self.pixmap.stroke_path(
                &path,
                &Self::paint(color),
                &stroke,
                Transform::identity(),
                None,
            );
        }
    }

    /// Encodes the canvas as PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, String> {
        self.pixmap.encode_png().map_err(|e| e.to_string())
    }

    /// Image size in pixels (width, height).
    pub fn size(&self) -> (u32, u32) {
        (self.pixmap.width(), self.pixmap.height())
    }
}

/// Colour of an obstacle by material name.
fn material_color(name: &str) -> Rgba {
    match name {
        "glass" => [120, 190, 230, 200],
        "metal" => [110, 120, 135, 255],
        "wood" => [170, 120, 70, 255],
        "fabric" => [150, 110, 160, 255],
        "absorber" | "acoustic_foam" => [30, 30, 30, 255],
        "person" => [220, 60, 60, 255],
        "plastic" => [90, 170, 110, 255],
        "brick" => [170, 80, 60, 255],
        "concrete" => [120, 120, 120, 255],
        _ => [70, 70, 70, 255],
    }
}

/// Draws `world`: obstacles by material, actor paths, the planned route and its waypoints,
/// the start pose, and `driven` (the path actually driven) if given.
pub fn render_world(world: &World, driven: &[DVec2], px_per_m: f64) -> Canvas {
    let (lo, hi) = world.bounds();
    let mut canvas = Canvas::new(lo, hi, 0.5, px_per_m);
    for o in &world.obstacles {
        let color = material_color(&world.materials.get(o.material).name);
        match &o.shape {
            Shape::Wall {
                points,
                thickness_m,
            } => canvas.polyline(points, *thickness_m, color),
            Shape::Box {
                center,
                size_m,
                angle_rad,
            } => canvas.fill_polygon(&rectangle_corners(*center, *size_m, *angle_rad), color),
            Shape::Circle { center, radius_m } => canvas.fill_circle(*center, *radius_m, color),
            Shape::Polygon { points } => canvas.fill_polygon(points, color),
            Shape::Outline { points } => canvas.polyline(points, 0.04, color),
        }
    }
    for a in &world.actors {
        canvas.polyline(&a.path, 0.04, [220, 60, 60, 120]);
        canvas.fill_circle(a.position_at(0.0), a.radius_m, [220, 60, 60, 160]);
    }
    let start = world.robot.start;
    if let Trajectory::Waypoints { points, .. } = &world.robot.trajectory {
        let mut route = vec![start.translation()];
        route.extend_from_slice(points);
        canvas.polyline(&route, 0.03, [40, 90, 220, 140]);
        for &p in points {
            canvas.fill_circle(p, WAYPOINT_TOLERANCE_M * 0.4, [40, 90, 220, 200]);
        }
    }
    canvas.polyline(driven, 0.04, [230, 120, 0, 255]);
    canvas.fill_circle(start.translation(), 0.18, [0, 160, 80, 220]);
    canvas.polyline(
        &[
            start.translation(),
            start.translation() + start.heading() * 0.4,
        ],
        0.05,
        [0, 100, 50, 255],
    );
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_paints_the_pixels_whose_centres_it_holds() {
        let mut canvas = Canvas::new(DVec2::ZERO, DVec2::ONE, 0.0, 10.0);
        assert_eq!(canvas.size(), (10, 10));
        canvas.fill_box(DVec2::new(0.2, 0.0), DVec2::new(0.5, 0.3), [0, 0, 0, 255]);
        // Off the canvas, partly and wholly: clipped, nothing panics.
        canvas.fill_box(
            DVec2::new(0.95, -3.0),
            DVec2::new(5.0, 0.05),
            [0, 0, 0, 255],
        );
        canvas.fill_box(DVec2::new(3.0, 3.0), DVec2::new(4.0, 4.0), [0, 0, 0, 255]);
        let black: Vec<(u32, u32)> = (0..10)
            .flat_map(|y| (0..10).map(move |x| (x, y)))
            .filter(|&(x, y)| canvas.pixmap.pixel(x, y).is_some_and(|p| p.red() == 0))
            .collect();
        let mut want: Vec<(u32, u32)> = (7..10).flat_map(|y| (2..5).map(move |x| (x, y))).collect();
        want.push((9, 9));
        want.sort_by_key(|&(x, y)| (y, x));
        assert_eq!(black, want);
    }
}
