//! `bindsim worlds list|show|render`.

use crate::cli::WorldsCommand;
use anyhow::Context;
use glam::DVec2;
use sim::world::{Shape, Trajectory};
use sim::world_file::load_world;
use std::collections::BTreeMap;
use std::process::ExitCode;

pub fn run(command: &WorldsCommand) -> anyhow::Result<ExitCode> {
    match command {
        WorldsCommand::List => {
            println!("shipped worlds (embedded; use the name with --world):");
            for name in sim::shipped::names() {
                let w = load_world(name)?;
                println!("  {name:<10} {}", w.description);
            }
            println!("procedural worlds (unlimited; use procedural:KIND:SEED):");
            for kind in sim::procedural::Kind::ALL {
                println!("  procedural:{kind}:SEED");
            }
            Ok(ExitCode::SUCCESS)
        }
        WorldsCommand::Show { name, toml } => {
            if *toml {
                let text =
                    match sim::shipped::source(name) {
                        Some(t) => t.to_string(),
                        None => sim::files::read_text(std::path::Path::new(name)).with_context(
                            || format!("{name}: not a shipped world or a readable file"),
                        )?,
                    };
                load_world(name)?;
                print!("{text}");
                return Ok(ExitCode::SUCCESS);
            }
            let w = load_world(name)?;
            show(&w);
            Ok(ExitCode::SUCCESS)
        }
        WorldsCommand::Render {
            name,
            out,
            px_per_m,
            seed,
        } => {
            if !(px_per_m.is_finite() && *px_per_m > 0.0) {
                anyhow::bail!("--px-per-m must be positive, got {px_per_m}");
            }
            sim::files::check_out_file(out, &[std::path::Path::new(name)])
                .map_err(|e| anyhow::anyhow!("--out {e}"))?;
            let w = load_world(name)?;
            let driven = drive(&w, *seed);
            let canvas = sim::render::render_world(&w, &driven, *px_per_m);
            let png = canvas.encode_png().map_err(anyhow::Error::msg)?;
            sim::files::write_atomic(out, &png).with_context(|| format!("{}", out.display()))?;
            let (wpx, hpx) = canvas.size();
            eprintln!("wrote {} ({wpx}x{hpx} px)", out.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The path the robot drives (ground truth every 100 ms) until its task ends (≤ 30 min).
fn drive(world: &sim::World, seed: u64) -> Vec<DVec2> {
    let mut s = sim::Simulator::new(world.clone(), sim::SimConfig::default(), seed);
    let mut path = vec![s.world_from_robot().translation()];
    let mut t = 0;
    while !s.is_done() && t < 30 * 60 * 1_000_000_000i64 {
        t += 100_000_000;
        s.advance_to(t);
        path.push(s.world_from_robot().translation());
    }
    path
}

fn show(w: &sim::World) {
    let (lo, hi) = w.bounds();
    println!("world        {}", w.name);
    println!("description  {}", w.description);
    println!(
        "extent       {:.1} x {:.1} m  (x {:.1}..{:.1}, y {:.1}..{:.1})",
        hi.x - lo.x,
        hi.y - lo.y,
        lo.x,
        hi.x,
        lo.y,
        hi.y
    );
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    let mut materials: BTreeMap<String, usize> = BTreeMap::new();
    for o in &w.obstacles {
        let k = match o.shape {
            Shape::Wall { .. } => "walls",
            Shape::Box { .. } => "boxes",
            Shape::Circle { .. } => "circles",
            Shape::Polygon { .. } => "polygons",
            Shape::Outline { .. } => "outlines",
        };
        *kinds.entry(k).or_default() += 1;
        *materials
            .entry(w.materials.get(o.material).name.clone())
            .or_default() += 1;
    }
    let join = |m: Vec<String>| m.join(", ");
    println!(
        "obstacles    {}",
        join(kinds.iter().map(|(k, n)| format!("{n} {k}")).collect())
    );
    println!(
        "materials    {}",
        join(materials.iter().map(|(k, n)| format!("{k} ×{n}")).collect())
    );
    let surfaces = sim::surfaces::Surfaces::of(w);
    println!(
        "surfaces     {} faces, {} edges, {} posts (what radar and sonar reflect off)",
        surfaces.faces.len(),
        surfaces.edges.len(),
        surfaces.posts.len()
    );
    println!("actors       {}", w.actors.len());
    let s = w.robot.start;
    println!(
        "start        ({:.2}, {:.2}) heading {:.0}°",
        s.x_m,
        s.y_m,
        s.theta_rad.to_degrees()
    );
    match &w.robot.trajectory {
        Trajectory::Waypoints {
            points,
            speed_mps,
            laps,
        } => {
            let mut route = vec![s.translation()];
            route.extend_from_slice(points);
            let len: f64 = route.windows(2).map(|p| p[0].distance(p[1])).sum();
            println!(
                "task         {} waypoints × {laps} lap(s), {:.1} m per lap at {speed_mps} m/s",
                points.len(),
                len
            );
        }
        Trajectory::Explore {
            duration_s,
            speed_mps,
        } => println!("task         explore for {duration_s} s at {speed_mps} m/s"),
    }
}
