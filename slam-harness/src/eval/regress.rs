//! `bindsim regress`: every scenario of a folder run, and judged against its thresholds.

use crate::eval::run;
use crate::eval::scenario::{External, Scenario};
use crate::io::input::{self, InputError, InputSpec, Reference};
use crate::slam::SlamOptions;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

/// Why a scenario could not be run (a scenario that runs and misses its thresholds is an
/// [`Outcome`] with problems, not an error).
#[derive(Debug, thiserror::Error)]
pub enum RegressError {
    /// Its input could not be loaded or simulated.
    #[error("scenario {scenario}")]
    Input {
        /// The scenario's name.
        scenario: String,
        /// Why.
        #[source]
        source: InputError,
    },
    /// Its outputs could not be written.
    #[error("{}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// What one scenario's run measured, and whether it met its thresholds.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The scenario.
    pub scenario: Scenario,
    /// APE RMSE of the estimate, metres, if the truth is known.
    pub ape_rmse_m: Option<f64>,
    /// Map IoU with the reference map, if the world is known.
    pub map_iou: Option<f64>,
    /// SLAM throughput, scans per second.
    pub scans_per_s: f64,
    /// Wall time of the scenario (simulation, SLAM, evaluation), seconds.
    pub seconds: f64,
    /// Each threshold missed, worded; empty when the scenario passes.
    pub problems: Vec<String>,
}

impl Outcome {
    /// Whether every threshold held.
    pub fn passed(&self) -> bool {
        self.problems.is_empty()
    }
}

/// The thresholds of `scenario` missed by a run with this APE RMSE (metres) and map IoU,
/// worded.
pub fn judge(scenario: &Scenario, ape_rmse_m: Option<f64>, map_iou: Option<f64>) -> Vec<String> {
    let mut problems = Vec::new();
    match ape_rmse_m {
        Some(v) if v <= scenario.ape_rmse_max_m => {}
        Some(v) => problems.push(format!(
            "APE RMSE {v:.4} m > {:.4} m",
            scenario.ape_rmse_max_m
        )),
        None => problems.push("no ground truth to compute APE".into()),
    }
    if let Some(min) = scenario.map_iou_min {
        match map_iou {
            Some(v) if v >= min => {}
            Some(v) => problems.push(format!("map IoU {v:.3} < {min:.3}")),
            None => problems.push("no map IoU".into()),
        }
    }
    problems
}

/// Runs `scenario` with the default SLAM options and its odometry mode, writes the run into
/// `out` (replacing what was there), and judges it; the drive is simulated on `threads` threads.
pub fn run_scenario(
    scenario: &Scenario,
    out: &Path,
    threads: usize,
) -> Result<Outcome, RegressError> {
    let start = Instant::now();
    let io = |source| RegressError::Io {
        path: out.into(),
        source,
    };
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(io)?;
    }
    let spec = InputSpec {
        input: scenario.world.clone(),
        source: scenario.source.clone(),
        sequence: 0,
        reference: Reference::None,
        seed: scenario.seed,
        faults: scenario.faults.measured(),
        grid: None,
    };
    let input = input::open(&spec, out, threads).map_err(|source| RegressError::Input {
        scenario: scenario.name.clone(),
        source,
    })?;
    let input = if scenario.faults.is_empty() {
        input
    } else {
        let (faulted, record) = crate::io::faults::inject(&input, &scenario.faults, scenario.seed);
        let text = serde_json::to_string(&record).map_err(|e| io(std::io::Error::other(e)))?;
        std::fs::create_dir_all(out).map_err(io)?;
        sim::files::write_atomic(&out.join("faults.json"), text.as_bytes()).map_err(io)?;
        faulted
    };
    if let Some(external) = &scenario.external {
        return Ok(run_external(scenario, external, &input, out, start));
    }
    let options = SlamOptions {
        odometry: scenario.odometry,
        ..SlamOptions::default()
    };
    let run = run::run(&input, options, &scenario.world, &scenario.source.name());
    run::write(&run, out).map_err(io)?;
    let report = &run.report;
    let ape_rmse_m = report.ape.as_ref().map(|a| a.stats.rmse);
    Ok(Outcome {
        scenario: scenario.clone(),
        ape_rmse_m,
        map_iou: report.map_iou,
        scans_per_s: report.scans_per_s,
        seconds: start.elapsed().as_secs_f64(),
        problems: judge(scenario, ape_rmse_m, report.map_iou),
    })
}

/// The log of an external SLAM's stdout and stderr, in its scenario's folder.
pub const EXTERNAL_LOG: &str = "external.log";

/// Runs `scenario`'s external SLAM on its recorded drive (`out/corpus`) and judges what it
/// wrote as a built-in run is judged: APE against the truth (robot base, SE(2) aligned) and,
/// if it writes a map, IoU with the world seen from the true route. A command that fails,
/// runs past its timeout or writes no trajectory is a failed scenario with the reason.
fn run_external(
    scenario: &Scenario,
    external: &External,
    input: &input::Input,
    out: &Path,
    start: Instant,
) -> Outcome {
    let Expanded {
        dir,
        out,
        command,
        trajectory,
        map,
    } = Expanded::of(scenario, external, out);
    let fail = |problem: String| Outcome {
        scenario: scenario.clone(),
        ape_rmse_m: None,
        map_iou: None,
        scans_per_s: 0.0,
        seconds: start.elapsed().as_secs_f64(),
        problems: vec![problem],
    };
    if let Err(e) = write_bag_if_used(external, &out) {
        return fail(format!("could not write the drive as a ROS 2 bag: {e}"));
    }
    let ran = Instant::now();
    if let Err(problem) = run_command(&command, &dir, &out.join(EXTERNAL_LOG), external.timeout_s) {
        return fail(format!("external SLAM {problem}"));
    }
    let secs = ran.elapsed().as_secs_f64();
    let estimate = match read_estimate(&trajectory) {
        Ok(t) => t,
        Err(problem) => return fail(problem),
    };
    let truth = input
        .ground_truth
        .as_ref()
        .map(|g| run::to_base(g, input.robot_from_sensor));
    let ape_rmse_m = truth
        .as_ref()
        .map(|g| run::reported_ape(&estimate, g).stats.rmse);
    let mut problems = Vec::new();
    let map_iou = match (&map, &truth) {
        (Some(path), Some(truth)) => match external_map_iou(path, scenario, truth) {
            Ok(iou) => Some(iou),
            Err(e) => {
                problems.push(format!("external SLAM's map: {e}"));
                None
            }
        },
        _ => None,
    };
    problems.extend(judge(scenario, ape_rmse_m, map_iou));
    Outcome {
        scenario: scenario.clone(),
        ape_rmse_m,
        map_iou,
        scans_per_s: input.scans.len() as f64 / secs.max(1e-9),
        seconds: start.elapsed().as_secs_f64(),
        problems,
    }
}

/// An external SLAM's command and output paths with the scenario's placeholders filled in:
/// absolute paths, shell-quoted in the command.
struct Expanded {
    /// The scenario file's folder, where the command runs.
    dir: PathBuf,
    /// The scenario's output folder.
    out: PathBuf,
    command: String,
    trajectory: PathBuf,
    map: Option<PathBuf>,
}

impl Expanded {
    fn of(scenario: &Scenario, external: &External, out: &Path) -> Expanded {
        let dir = scenario
            .file
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        // Absolute: the command runs in the scenario's folder.
        let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        let (dir, out) = (absolute(dir), absolute(out));
        let value = |name: &str| -> String {
            match name {
                "corpus" => out.join("corpus").display().to_string(),
                "bag" => out.join("bag").display().to_string(),
                "out" => out.display().to_string(),
                "dir" => dir.display().to_string(),
                _ => scenario.world.clone(),
            }
        };
        let quoted = |name: &str| format!("'{}'", value(name).replace('\'', "'\\''"));
        let command = External::expand(&external.command, &quoted);
        let trajectory = PathBuf::from(External::expand(&external.trajectory, &value));
        let map = external
            .map
            .as_ref()
            .map(|m| PathBuf::from(External::expand(m, &value)));
        Expanded {
            dir,
            out,
            command,
            trajectory,
            map,
        }
    }
}

/// The external SLAM's trajectory at `path`, or why it is not usable (unreadable or empty).
fn read_estimate(path: &Path) -> Result<crate::io::trajectory::Trajectory, String> {
    match crate::io::trajectory::Trajectory::read_tum(path) {
        Ok(t) if !t.is_empty() => Ok(t),
        Ok(_) => Err(format!("external SLAM wrote an empty {}", path.display())),
        Err(e) => Err(format!("external SLAM wrote no usable trajectory: {e}")),
    }
}

/// Writes the drive (`out/corpus`) as a ROS 2 bag at `out/bag` when the command, the
/// trajectory or the map names `{bag}`.
fn write_bag_if_used(external: &External, out: &Path) -> Result<(), String> {
    let uses_bag = [
        Some(&external.command),
        Some(&external.trajectory),
        external.map.as_ref(),
    ]
    .into_iter()
    .flatten()
    .any(|t| t.contains("{bag}"));
    if !uses_bag {
        return Ok(());
    }
    let bag = out.join("bag");
    std::fs::create_dir_all(&bag).map_err(|e| e.to_string())?;
    sensors::corpus::ros2::export_ros2(&out.join("corpus"), &bag).map_err(|e| e.to_string())?;
    Ok(())
}

/// The IoU of the map at `path` with `scenario`'s world seen from the true route `truth`.
fn external_map_iou(
    path: &Path,
    scenario: &Scenario,
    truth: &crate::io::trajectory::Trajectory,
) -> Result<f64, String> {
    let route = crate::eval::occupancy::route_poses(truth);
    let world = sim::world_file::load_world(&scenario.world).map_err(|e| e.to_string())?;
    crate::eval::occupancy::map_iou_against_world(path, &world, scenario.seed, Some(&route))
        .map(|iou| iou.iou)
        .map_err(|e| e.to_string())
}

/// Runs `command` with `sh -c` in `dir`, its output into `log`, killing it (and what it
/// started: it leads its own process group) after `timeout_s`; why it failed, if it did.
fn run_command(command: &str, dir: &Path, log: &Path, timeout_s: f64) -> Result<(), String> {
    use std::os::unix::process::CommandExt;
    let file = std::fs::File::create(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let err = file
        .try_clone()
        .map_err(|e| format!("{}: {e}", log.display()))?;
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg(command)
        .current_dir(dir)
        .stdin(std::process::Stdio::null())
        .stdout(file)
        .stderr(err)
        .process_group(0)
        .spawn()
        .map_err(|e| format!("could not start: {e}"))?;
    let deadline = Instant::now() + std::time::Duration::from_secs_f64(timeout_s);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if Instant::now() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            Ok(None) => {
                // The whole group (`sh` and whatever it started): its id is the child's pid.
                let group = i32::try_from(child.id())
                    .ok()
                    .filter(|&pid| pid > 1)
                    .and_then(rustix::process::Pid::from_raw);
                if let Some(group) = group {
                    let _ =
                        rustix::process::kill_process_group(group, rustix::process::Signal::KILL);
                }
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!("ran past its {timeout_s} s timeout and was killed"));
            }
            Err(e) => return Err(format!("could not be waited for: {e}")),
        }
    };
    if status.success() {
        return Ok(());
    }
    let last = std::fs::read_to_string(log)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_default();
    Err(format!(
        "exited with {status} (last line of {}: {})",
        log.display(),
        if last.is_empty() { "none" } else { last.trim() }
    ))
}

/// Runs every scenario, `jobs` at a time, each into `root/<name>`, and hands each outcome to
/// `on_outcome` in scenario order as soon as it and those before it are done. Stops taking new
/// scenarios at the first error and returns it.
pub fn run_scenarios(
    scenarios: &[Scenario],
    root: &Path,
    jobs: usize,
    on_outcome: &(dyn Fn(&Outcome) + Sync),
) -> Result<Vec<Outcome>, RegressError> {
    let jobs = jobs.clamp(1, scenarios.len().max(1));
    // The cores left to each job simulate its drive; a drive is the same on any thread count.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    in_order_on_threads(
        scenarios.len(),
        jobs,
        |i| {
            let s = &scenarios[i];
            run_scenario(s, &root.join(&s.name), threads)
        },
        on_outcome,
    )
}

/// `work(0..n)` on `jobs` threads, each taking the next index; results go to `on_result` in
/// index order as soon as they and those before them are done. Stops taking new indices at the
/// first error, and returns the error of the lowest index.
fn in_order_on_threads<T: Send, E: Send>(
    n: usize,
    jobs: usize,
    work: impl Fn(usize) -> Result<T, E> + Sync,
    on_result: &(dyn Fn(&T) + Sync),
) -> Result<Vec<T>, E> {
    let next = AtomicUsize::new(0);
    // Finished results, and how many of them have been handed on.
    let done: Mutex<(usize, BTreeMap<usize, T>)> = Mutex::new((0, BTreeMap::new()));
    // The error of the lowest index: every index below a failing one was taken before it, so
    // this is the first failing scenario in order, whatever finished first.
    let first_error: Mutex<Option<(usize, E)>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    if lock(&first_error).is_some() {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= n {
                        break;
                    }
                    match work(i) {
                        Ok(result) => {
                            let mut guard = lock(&done);
                            let (handed_on, results) = &mut *guard;
                            results.insert(i, result);
                            while let Some(r) = results.get(handed_on) {
                                on_result(r);
                                *handed_on += 1;
                            }
                        }
                        Err(e) => {
                            let mut slot = lock(&first_error);
                            if slot.as_ref().is_none_or(|(j, _)| i < *j) {
                                *slot = Some((i, e));
                            }
                        }
                    }
                }
            });
        }
    });
    if let Some((_, e)) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let (_, results) = done.into_inner().unwrap_or_else(|p| p.into_inner());
    Ok(results.into_values().collect())
}

/// The mutex's value; a panic on another thread holding it does not hide the results.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// JUnit XML of the outcomes, one test case per scenario.
pub fn junit_xml(suite: &str, outcomes: &[Outcome]) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let failures = outcomes.iter().filter(|o| !o.passed()).count();
    let total: f64 = outcomes.iter().map(|o| o.seconds).sum();
    let mut xml = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" time=\"{total:.3}\">\n",
        esc(suite),
        outcomes.len()
    );
    for o in outcomes {
        xml.push_str(&format!(
            "    <testcase classname=\"{}\" name=\"{}\" time=\"{:.3}\"",
            esc(suite),
            esc(&o.scenario.name),
            o.seconds
        ));
        if o.passed() {
            xml.push_str("/>\n");
        } else {
            xml.push_str(&format!(
                ">\n      <failure message=\"{}\"/>\n    </testcase>\n",
                esc(&o.problems.join("; "))
            ));
        }
    }
    xml.push_str("  </testsuite>\n</testsuites>\n");
    xml
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::scenario::parse_scenario;
    use std::time::Duration;

    fn scenario(name: &str, map_iou_min: Option<f64>) -> Scenario {
        let mut text = format!(
            "name = \"{name}\"\nworld = \"office\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n"
        );
        if let Some(v) = map_iou_min {
            text.push_str(&format!("map_iou_min = {v}\n"));
        }
        parse_scenario(&text, Path::new("s.toml")).expect("valid")
    }

    #[test]
    fn a_run_is_judged_on_every_threshold() {
        let s = scenario("t", Some(0.5));
        assert!(judge(&s, Some(0.03), Some(0.5)).is_empty());
        assert_eq!(
            judge(&s, Some(0.031), Some(0.49)),
            ["APE RMSE 0.0310 m > 0.0300 m", "map IoU 0.490 < 0.500"]
        );
        assert_eq!(
            judge(&s, None, None),
            ["no ground truth to compute APE", "no map IoU"]
        );
        assert!(judge(&scenario("u", None), Some(0.01), None).is_empty());
    }

    #[test]
    fn results_are_handed_on_in_order_whatever_finishes_first() {
        let seen = Mutex::new(Vec::new());
        // Early indices take longest, so later ones finish first on the other threads.
        let results = in_order_on_threads(
            6,
            3,
            |i| {
                std::thread::sleep(Duration::from_millis(5 * (6 - i as u64)));
                Ok::<usize, ()>(i * 10)
            },
            &|r| seen.lock().expect("lock").push(*r),
        )
        .expect("no errors");
        assert_eq!(results, [0, 10, 20, 30, 40, 50]);
        assert_eq!(*seen.lock().expect("lock"), results);
    }

    #[test]
    fn the_first_error_stops_the_run() {
        let started = AtomicUsize::new(0);
        let result = in_order_on_threads(
            100,
            1,
            |i| {
                started.fetch_add(1, Ordering::SeqCst);
                if i == 2 { Err(i) } else { Ok(i) }
            },
            &|_| {},
        );
        assert_eq!(result, Err(2));
        assert_eq!(started.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn junit_marks_failures() {
        let mut failed = Outcome {
            // Names in files cannot hold `<`; the escaping is for names made in code too.
            scenario: Scenario {
                name: "b<".into(),
                ..scenario("b", None)
            },
            ape_rmse_m: Some(0.1),
            map_iou: None,
            scans_per_s: 100.0,
            seconds: 2.0,
            problems: vec!["APE 0.1 > 0.03".into()],
        };
        let passed = Outcome {
            scenario: scenario("a", None),
            problems: Vec::new(),
            ..failed.clone()
        };
        failed.seconds = 1.5;
        let xml = junit_xml("bindsim.regress", &[passed, failed]);
        assert!(xml.contains("tests=\"2\" failures=\"1\" errors=\"0\" time=\"3.500\""));
        assert!(
            xml.contains("name=\"b&lt;\"")
                && xml.contains("<failure message=\"APE 0.1 &gt; 0.03\"/>")
        );
    }
}
