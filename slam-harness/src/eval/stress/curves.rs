//! Degradation curves: APE against severity, one line per fault, one panel per layer (LiDAR,
//! radar, sonar, odometry, timing, mounting). `curves.png` has no text (its legend is `report.md`'s and
//! `report.html`'s); `report.html` draws the same panels as inline SVG with axes and labels,
//! so it is one self-contained file.
//!
//! Axes: severity 0 (clean) to 5 across; APE on a log scale from 1 mm to 10 m up, grid lines
//! at each decade, the lost threshold dashed.

use super::report::{FaultRow, Report};
use glam::DVec2;
use sim::render::{Canvas, Rgba};

/// A panel's width and height in plot units (severity 0–5 across, four decades up).
const W: f64 = 6.0;
const H: f64 = 4.0;
/// log10 of the APE at the panel's bottom and top (1 mm, 10 m).
const LOG_LO: f64 = -3.0;
const LOG_HI: f64 = 1.0;
const PALETTE: [Rgba; 8] = [
    [31, 119, 180, 255],
    [255, 127, 14, 255],
    [44, 160, 44, 255],
    [214, 39, 40, 255],
    [148, 103, 189, 255],
    [140, 86, 75, 255],
    [227, 119, 194, 255],
    [127, 127, 127, 255],
];

/// The layers in panel order, by the prefix of their faults' names.
const LAYERS: [&str; 6] = ["lidar", "radar", "sonar", "odometry", "timing", "mounting"];

fn layers(report: &Report) -> Vec<(&'static str, Vec<&FaultRow>)> {
    LAYERS
        .iter()
        .map(|l| {
            let rows: Vec<&FaultRow> = report
                .faults
                .iter()
                .filter(|f| f.fault.split('.').next() == Some(*l))
                .collect();
            (*l, rows)
        })
        .filter(|(_, rows)| !rows.is_empty())
        .collect()
}

/// The plot point of `severity` and APE `ape_m`, in a panel's units.
fn at(severity: u8, ape_m: f64) -> DVec2 {
    let y = (ape_m.max(10f64.powf(LOG_LO)).log10() - LOG_LO) / (LOG_HI - LOG_LO) * H;
    DVec2::new(f64::from(severity) * W / 5.0, y.min(H))
}

/// The points of a fault's curve: the clean runs at severity 0, then each severity with a
/// mean APE.
fn curve(report: &Report, row: &FaultRow) -> Vec<DVec2> {
    let mut points: Vec<DVec2> = report
        .clean
        .ape_mean_m
        .map(|a| at(0, a))
        .into_iter()
        .collect();
    points.extend(
        row.cells
            .iter()
            .filter_map(|c| c.ape_mean_m.map(|a| at(c.severity, a))),
    );
    points
}

/// `curves.png`.
pub(super) fn png(report: &Report) -> Result<Vec<u8>, String> {
    let panels = layers(report);
    let gap = 1.0;
    let width = panels.len().max(1) as f64 * (W + gap) - gap;
    let mut canvas = Canvas::new(DVec2::ZERO, DVec2::new(width, H), 0.3, 80.0);
    for (i, (_, rows)) in panels.iter().enumerate() {
        let o = DVec2::new(i as f64 * (W + gap), 0.0);
        let frame = [
            o,
            o + DVec2::new(W, 0.0),
            o + DVec2::new(W, H),
            o + DVec2::new(0.0, H),
            o,
        ];
        canvas.fill_polygon(&frame[..4], [255, 255, 255, 255]);
        for d in 0..=4 {
            let y = f64::from(d) * H / 4.0;
            canvas.polyline(
                &[o + DVec2::new(0.0, y), o + DVec2::new(W, y)],
                0.01,
                [220, 220, 220, 255],
            );
        }
        for s in 0..=5u8 {
            let x = f64::from(s) * W / 5.0;
            canvas.polyline(
                &[o + DVec2::new(x, 0.0), o + DVec2::new(x, 0.1)],
                0.02,
                [0, 0, 0, 255],
            );
        }
        let lost = at(0, report.lost_ape_m).y;
        let mut x = 0.0;
        while x < W {
            canvas.polyline(
                &[
                    o + DVec2::new(x, lost),
                    o + DVec2::new((x + 0.1).min(W), lost),
                ],
                0.02,
                [200, 0, 0, 255],
            );
            x += 0.2;
        }
        canvas.polyline(&frame, 0.02, [0, 0, 0, 255]);
        for (k, row) in rows.iter().enumerate() {
            let points: Vec<DVec2> = curve(report, row).into_iter().map(|p| p + o).collect();
            let color = PALETTE[k % PALETTE.len()];
            canvas.polyline(&points, 0.04, color);
            for p in points {
                canvas.fill_circle(p, 0.06, color);
            }
        }
    }
    canvas.encode_png()
}

fn hex(c: Rgba) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// One panel as SVG, 60 px per plot unit, with axes, labels and its legend.
fn svg_panel(report: &Report, layer: &str, rows: &[&FaultRow]) -> String {
    let px = 60.0;
    let (left, top, bottom) = (60.0, 30.0, 40.0);
    let legend_w = 190.0;
    let (w, h) = (W * px, H * px);
    let x = |p: DVec2| left + p.x * px;
    let y = |p: DVec2| top + h - p.y * px;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" font-family="sans-serif" font-size="12">"#,
        left + w + legend_w,
        top + h + bottom
    );
    s.push_str(&format!(
        r#"<text x="{}" y="18" font-weight="bold">{}</text>"#,
        left,
        escape(layer)
    ));
    for d in 0..=4 {
        let p = DVec2::new(0.0, f64::from(d) * H / 4.0);
        let label = ["1 mm", "1 cm", "10 cm", "1 m", "10 m"][d as usize];
        s.push_str(&format!(
            r##"<line x1="{l}" x2="{r}" y1="{yy}" y2="{yy}" stroke="#ddd"/><text x="{tx}" y="{ty}" text-anchor="end">{label}</text>"##,
            l = left,
            r = left + w,
            yy = y(p),
            tx = left - 6.0,
            ty = y(p) + 4.0
        ));
    }
    for sev in 0..=5u8 {
        let p = DVec2::new(f64::from(sev) * W / 5.0, 0.0);
        let label = if sev == 0 {
            "clean".to_string()
        } else {
            sev.to_string()
        };
        s.push_str(&format!(
            r#"<text x="{}" y="{}" text-anchor="middle">{label}</text>"#,
            x(p),
            top + h + 16.0
        ));
    }
    s.push_str(&format!(
        r#"<text x="{}" y="{}" text-anchor="middle">severity</text>"#,
        left + w / 2.0,
        top + h + 34.0
    ));
    let lost = at(0, report.lost_ape_m);
    s.push_str(&format!(
        r##"<line x1="{}" x2="{}" y1="{yy}" y2="{yy}" stroke="#c00" stroke-dasharray="6,4"/><text x="{}" y="{}" fill="#c00">lost</text>"##,
        left,
        left + w,
        left + w - 30.0,
        y(lost) - 4.0,
        yy = y(lost)
    ));
    s.push_str(&format!(
        r#"<rect x="{left}" y="{top}" width="{w}" height="{h}" fill="none" stroke="black"/>"#
    ));
    for (k, row) in rows.iter().enumerate() {
        let color = hex(PALETTE[k % PALETTE.len()]);
        let points: Vec<String> = curve(report, row)
            .iter()
            .map(|p| format!("{:.1},{:.1}", x(*p), y(*p)))
            .collect();
        s.push_str(&format!(
            r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="2"/>"#,
            points.join(" ")
        ));
        for p in curve(report, row) {
            s.push_str(&format!(
                r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{color}"/>"#,
                x(p),
                y(p)
            ));
        }
        let ly = top + 14.0 + 18.0 * k as f64;
        s.push_str(&format!(
            r#"<line x1="{a}" x2="{b}" y1="{ly}" y2="{ly}" stroke="{color}" stroke-width="3"/><text x="{t}" y="{ty}">{}</text>"#,
            escape(&row.fault),
            a = left + w + 12.0,
            b = left + w + 32.0,
            t = left + w + 38.0,
            ty = ly + 4.0
        ));
    }
    s.push_str("</svg>");
    s
}

/// Appends an HTML table.
fn html_table(s: &mut String, header: &[String], rows: &[Vec<String>]) {
    s.push_str("<table><tr>");
    for h in header {
        s.push_str(&format!("<th>{}</th>", escape(h)));
    }
    s.push_str("</tr>");
    for row in rows {
        s.push_str("<tr>");
        for c in row {
            s.push_str(&format!("<td>{}</td>", escape(c)));
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
}

/// `report.html`: the curves as inline SVG and the tables, in one file.
pub(super) fn html(report: &Report) -> String {
    let mut body = String::new();
    for (layer, rows) in layers(report) {
        body.push_str(&svg_panel(report, layer, &rows));
        body.push('\n');
    }
    let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.3}"));
    let (header, rows) = report.table();
    let mut table = String::from(
        "<p>APE mean in metres (95 % interval half-width), success rate, per severity:</p>",
    );
    html_table(&mut table, &header, &rows);
    if let Some(model) = &report.model {
        let (paragraphs, header, rows) = report.model_section(model);
        for p in paragraphs {
            table.push_str(&format!("<p>{}</p>", escape(&p)));
        }
        html_table(&mut table, &header, &rows);
    }
    format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>bindsim stress: {input}</title>\
         <style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #ccc;padding:3px 6px;font-size:13px}}</style></head><body>\
         <h1>Stress report: {input}</h1><p>Source {source}, odometry {odometry}, {seeds} seed(s). \
         Clean APE {clean} m, map IoU {iou}. Runs {runs}: crashed {crashed}, lost {lost} (APE over \
         {lost_m} m). Mean success rate {success:.0} %, mRR {mrr}.</p>\n{body}\n{table}</body></html>\n",
        input = escape(&report.input),
        source = escape(&report.source),
        odometry = report.odometry,
        seeds = report.seeds,
        clean = f(report.clean.ape_mean_m),
        iou = f(report.clean.map_iou_mean),
        runs = report.runs,
        crashed = report.crashed,
        lost = report.lost,
        lost_m = report.lost_ape_m,
        success = 100.0 * report.mean_success_rate,
        mrr = f(report.mean_resilience_rate),
    )
}
