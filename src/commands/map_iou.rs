//! `bindsim map-iou`.

use crate::cli::MapIouArgs;
use sim::Pose2;
use sim::occupancy_map::map_server::read_map;
use slam_harness::eval::occupancy::{self, occupied_points_of_map};
use std::process::ExitCode;

pub fn run(args: &MapIouArgs) -> anyhow::Result<ExitCode> {
    if args.route.is_some() && args.world.is_none() {
        anyhow::bail!("--route: the surfaces seen from a route are a world's; give --world");
    }
    let initial = args.initial.as_deref().map(parse_pose).transpose()?;
    let map = read_map(&args.map)?;
    let points = occupied_points_of_map(&map);
    if points.is_empty() {
        anyhow::bail!("{}: no occupied cell to score", args.map.display());
    }
    let (reference, start, against) = match (&args.world, &args.reference) {
        (Some(world), _) => {
            let w = sim::world_file::load_world(world)?;
            let route = match &args.route {
                Some(path) => {
                    let t = slam_harness::io::trajectory::Trajectory::read_tum(path)?;
                    Some(occupancy::route_poses(&t))
                }
                None => None,
            };
            let (reference, start) = occupancy::world_reference(
                &w,
                args.seed,
                occupancy::REFERENCE_RANGE_M,
                route.as_deref(),
            );
            (reference, start, format!("world {world}"))
        }
        (None, Some(path)) => {
            let other = read_map(path)?;
            let reference = occupied_points_of_map(&other);
            if reference.is_empty() {
                anyhow::bail!("{}: no occupied cell to score against", path.display());
            }
            (reference, Pose2::IDENTITY, path.display().to_string())
        }
        (None, None) => anyhow::bail!("give --world WORLD or --ref MAP.yaml"),
    };
    let iou = occupancy::map_iou(
        &points,
        &reference,
        map.resolution_m,
        initial.unwrap_or(start),
    );
    let report = serde_json::json!({
        "map": args.map.display().to_string(),
        "against": against,
        "iou": iou.iou,
        "reference_from_map": iou.b_from_a,
        "occupied_cells": points.len(),
        "reference_points": reference.len(),
        "resolution_m": map.resolution_m,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}

/// `X,Y,DEG` as a pose.
fn parse_pose(text: &str) -> anyhow::Result<Pose2> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--initial {text}: expected X,Y,DEG (three numbers)"))?;
    match v[..] {
        [x, y, deg] if v.iter().all(|n| n.is_finite()) => Ok(Pose2::new(x, y, deg.to_radians())),
        _ => anyhow::bail!("--initial {text}: expected X,Y,DEG (three finite numbers)"),
    }
}
