//! Bad flags, for every command: one line, exit code 2.

use crate::support::*;

#[test]
fn bad_flags_are_one_line_errors_with_exit_code_2() {
    let dir = tmp();
    let d = path_str(dir.path());
    for args in [
        vec!["generate", "--preset", "nope", "--out", d],
        vec![
            "generate", "--preset", "quick", "--out", d, "--shard", "2", "--of", "2",
        ],
        vec![
            "generate",
            "--preset",
            "quick",
            "--out",
            d,
            "--threads",
            "0",
        ],
        vec![
            "generate",
            "--preset",
            "quick",
            "--out",
            d,
            "--samples",
            "0",
        ],
        vec!["generate", "--world", "no-such-world", "--out", d],
        vec!["generate", "--world", "procedural:castle:1", "--out", d],
        vec!["inspect", d],
        vec![
            "worlds",
            "render",
            "hallway",
            "--out",
            d,
            "--px-per-m",
            "-1",
        ],
    ] {
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
    }
    // A config file with a typo names the file and line.
    let bad_config = dir.path().join("bad.toml");
    std::fs::write(&bad_config, "[grid]\nazimuth_binz = 96\n").expect("write");
    let out = run(&[
        "generate",
        "--preset",
        "quick",
        "--out",
        d,
        "--config",
        path_str(&bad_config),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("azimuth_binz"), "{}", stderr(&out));
    assert_eq!(stderr(&out).lines().count(), 1);
    // clap's own usage errors also exit with 2.
    assert_eq!(run(&["generate", "--out", d]).status.code(), Some(2));
}

#[test]
fn a_bad_setting_is_named_by_the_flag_that_sets_it() {
    let dir = tmp();
    let d = path_str(dir.path());
    let shard = [
        "generate", "--preset", "quick", "--out", d, "--shard", "2", "--of", "2",
    ];
    assert_eq!(
        stderr(&run(&shard)).trim(),
        "error: --shard/--of: 2 of 2: need 0 <= K < N"
    );
    let sources = [
        "predict",
        "--model",
        d,
        "--data",
        d,
        "--out",
        d,
        "--sources",
        "radar,sonar",
    ];
    let err = stderr(&run(&sources));
    assert!(
        err.starts_with("error: --fusion: several sources need fusion"),
        "{err}"
    );
    let out = run(&["train", "--stage", "2", "--data", d, "--out", d]);
    let err = stderr(&out);
    assert!(
        err.starts_with("error: --modality: radar or sonar is required"),
        "{err}"
    );
    let out = run(&[
        "train",
        "--stage",
        "1",
        "--data",
        d,
        "--out",
        d,
        "--variant",
        "nope",
    ]);
    assert!(
        stderr(&out).starts_with("error: --variant: unknown variant \"nope\""),
        "{}",
        stderr(&out)
    );
    // --set names the key, and says what is wrong with it, on one line with exit code 2.
    for (set, expected) in [
        (
            "weights.latnet=1",
            "error: --set weights.latnet: unknown field `latnet`",
        ),
        (
            "weights.latent=-1",
            "error: --set weights.latent: must be a finite weight",
        ),
        (
            "schedule=linear",
            "error: --set schedule: unknown variant `linear`",
        ),
        ("steps", "error: --set steps: expected KEY=VALUE"),
    ] {
        let out = run(&[
            "train",
            "--stage",
            "2",
            "--modality",
            "radar",
            "--data",
            d,
            "--out",
            d,
            "--set",
            set,
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert_eq!(err.lines().count(), 1, "{set}: {err}");
        assert!(err.starts_with(expected), "{set}: {err}");
    }
    // So does `slam --set`, before the input is read (the input here does not exist).
    for (set, expected) in [
        (
            "resolutions_m=0.1",
            "error: --set resolutions_m: unknown field `resolutions_m`",
        ),
        (
            "rescue.poor_score=-1",
            "error: --set rescue.poor_score: must be a finite number",
        ),
        (
            "resolution_m=0",
            "error: --set resolution_m: must be at least 0.005 m",
        ),
    ] {
        let out = run(&[
            "slam",
            "--input",
            "no-such-corpus",
            "--out",
            d,
            "--set",
            set,
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert_eq!(err.lines().count(), 1, "{set}: {err}");
        assert!(err.starts_with(expected), "{set}: {err}");
    }
}
