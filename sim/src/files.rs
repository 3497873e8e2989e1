//! Files in and out. Reading other people's files whole, within a limit: a regular file of
//! at most [`max_file_bytes`], refused before anything is allocated for it; a path to a device
//! (`/dev/zero`), a pipe or a folder, or a file past the limit, is an error naming it. Writing
//! every artefact atomically ([`write_atomic`]: a killed run never leaves half a file under
//! the final name).

use std::io::Read;
use std::path::Path;

/// The largest file any reader takes whole unless `BINDSIM_MAX_FILE_MIB` says otherwise,
/// bytes: 4 GiB, twice a 200,000-sample corpus's shards together and 250× a
/// 200,000-wall world file.
pub const DEFAULT_MAX_FILE_BYTES: u64 = 4 << 30;

/// The environment variable that raises (or lowers) the limit, in MiB.
pub const MAX_FILE_ENV: &str = "BINDSIM_MAX_FILE_MIB";

/// The limit in force, bytes: [`MAX_FILE_ENV`] when it holds a whole number of MiB, else
/// [`DEFAULT_MAX_FILE_BYTES`].
pub fn max_file_bytes() -> u64 {
    std::env::var(MAX_FILE_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .map(|mib| mib.saturating_mul(1 << 20))
        .unwrap_or(DEFAULT_MAX_FILE_BYTES)
}

/// The bytes of the regular file at `path`, if it is at most `limit` bytes.
pub fn read_bytes_within(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    if meta.len() > limit {
        return Err(too_large(meta.len(), limit));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // `take`: a file that grows while it is read stops at the limit too.
    std::fs::File::open(path)?
        .take(limit + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64, limit));
    }
    Ok(bytes)
}

/// [`read_bytes_within`] the limit in force.
pub fn read_bytes(path: &Path) -> std::io::Result<Vec<u8>> {
    read_bytes_within(path, max_file_bytes())
}

/// [`read_bytes`] as UTF-8 text.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_bytes(path)?).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "not UTF-8 text (stream did not contain valid UTF-8)",
        )
    })
}

/// Reads a decompressing `reader` to its end unless it gives more than `limit` bytes (a
/// gzip file of 4 MB can hold 4 GB of zeros).
pub fn read_to_end_within(reader: impl Read, limit: u64) -> std::io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    reader.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "decompresses to more than {} MiB, the limit ({MAX_FILE_ENV} raises it)",
                limit >> 20
            ),
        ));
    }
    Ok(bytes)
}

/// The temporary name `path` is written under until it is complete: `NAME.PID.partial`
/// beside it (the process id keeps concurrent jobs of a sharded run apart).
pub fn partial_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".{}.partial", std::process::id()));
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically: [`partial_path`], fsync, rename over `path`, fsync the
/// folder. A reader, or a rerun after SIGKILL or power loss, sees the old file or the new one,
/// never a mixture.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let partial = partial_path(path);
    let written = std::fs::File::create(&partial).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    if let Err(e) = written.and_then(|()| std::fs::rename(&partial, path)) {
        let _ = std::fs::remove_file(&partial);
        return Err(e);
    }
    sync_dir(path);
    Ok(())
}

/// Fsyncs the folder holding `path` so a rename into it is durable (best effort: not every
/// filesystem allows opening a folder).
pub fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent()
        && let Ok(d) = std::fs::File::open(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        })
    {
        let _ = d.sync_all();
    }
}

/// The file every output folder a command claims holds: `bindsim COMMAND`.
pub const OUT_MARK: &str = ".bindsim";

/// Readies `out` for the outputs of bindsim `command`, or says why it must not be used: it
/// is (or holds) one of `inputs`, it is the filesystem root, it is a file, it holds another
/// command's outputs, or it is a non-empty folder bindsim did not write. `earlier` recognises
/// an entry of a folder this command wrote before folders were marked. On success `out`
/// exists and carries [`OUT_MARK`].
pub fn claim_out_dir(
    out: &Path,
    command: &str,
    inputs: &[&Path],
    earlier: &dyn Fn(&Path) -> bool,
) -> Result<(), String> {
    let shown = out.display();
    let resolved = resolve(out).map_err(|e| format!("{shown}: {e}"))?;
    if resolved.parent().is_none() {
        return Err(format!(
            "{shown}: is the filesystem root; choose a new folder"
        ));
    }
    for input in inputs {
        if let Ok(i) = input.canonicalize()
            && i.starts_with(&resolved)
        {
            return Err(format!(
                "{shown}: is (or holds) the input {}; choose a new folder",
                input.display()
            ));
        }
    }
    match std::fs::metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(format!("{shown}: {e}")),
        Ok(meta) if !meta.is_dir() => return Err(format!("{shown}: is a file, not a folder")),
        Ok(_) => {
            let mark = out.join(OUT_MARK);
            match std::fs::read_to_string(&mark) {
                Ok(text) => {
                    let by = text.trim().strip_prefix("bindsim ").unwrap_or("?");
                    if by != command {
                        return Err(format!(
                            "{shown}: holds the outputs of bindsim {by}; choose a new folder"
                        ));
                    }
                }
                Err(_) => {
                    // A mark on its way in (a job of a sharded run beside this one) is ours.
                    let entries: Vec<_> = std::fs::read_dir(out)
                        .map_err(|e| format!("{shown}: {e}"))?
                        .filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| {
                            !p.file_name()
                                .is_some_and(|n| n.to_string_lossy().starts_with(OUT_MARK))
                        })
                        .collect();
                    if !entries.is_empty() && !entries.iter().any(|p| earlier(p)) {
                        return Err(format!(
                            "{shown}: holds files that bindsim {command} did not write; \
                             choose a new folder"
                        ));
                    }
                }
            }
        }
    }
    std::fs::create_dir_all(out).map_err(|e| format!("{shown}: {e}"))?;
    write_atomic(
        &out.join(OUT_MARK),
        format!("bindsim {command}\n").as_bytes(),
    )
    .map_err(|e| format!("{shown}: {e}"))
}

/// `Ok` if an output file may be written at `path`: not a folder, not one of `inputs`, and
/// not a file inside an input folder (a new file beside a corpus's shards is fine; replacing
/// its manifest is not).
pub fn check_out_file(path: &Path, inputs: &[&Path]) -> Result<(), String> {
    let shown = path.display();
    if path.is_dir() {
        return Err(format!("{shown}: is a folder; name a file"));
    }
    let resolved = resolve(path).map_err(|e| format!("{shown}: {e}"))?;
    for input in inputs {
        if let Ok(i) = input.canonicalize()
            && (resolved == i || (resolved.starts_with(&i) && path.exists()))
        {
            return Err(format!(
                "{shown}: would overwrite the input {}; choose another path",
                input.display()
            ));
        }
    }
    Ok(())
}

/// An `earlier` for [`claim_out_dir`]: an entry named one of `names`, where a name ending
/// in `*` is a prefix (`shard-*`).
pub fn named<'a>(names: &'a [&'a str]) -> impl Fn(&Path) -> bool + 'a {
    move |path: &Path| {
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            return false;
        };
        names.iter().any(|want| match want.strip_suffix('*') {
            Some(prefix) => name.starts_with(prefix),
            None => name == *want,
        })
    }
}

/// Removes the entries of `dir` that [`named`] `names` matches (an earlier run's outputs,
/// before a rerun writes its own); a missing `dir` has none.
pub fn remove_named(dir: &Path, names: &[&str]) -> std::io::Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    let matches = named(names);
    for entry in entries {
        let path = entry?.path();
        if matches(&path) {
            if path.is_dir() {
                std::fs::remove_dir_all(&path)?;
            } else {
                std::fs::remove_file(&path)?;
            }
        }
    }
    Ok(())
}

/// `path` made absolute with every symbolic link of its existing part resolved.
fn resolve(path: &Path) -> std::io::Result<std::path::PathBuf> {
    let absolute = std::path::absolute(path)?;
    let mut rest = Vec::new();
    let mut at = absolute.as_path();
    loop {
        if let Ok(real) = at.canonicalize() {
            return Ok(rest.iter().rev().fold(real, |p, name| p.join(name)));
        }
        match (at.parent(), at.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                at = parent;
            }
            _ => return Ok(absolute),
        }
    }
}

/// `Ok` if `name` can name a file or folder inside an output folder: letters, digits, `.`,
/// `-` and `_`, not starting with `.` (so not `..`), at most 128 bytes. A name from an input
/// file that is not is refused rather than changed, so two names never share an output.
pub fn check_file_name(name: &str) -> Result<(), String> {
    let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_');
    if name.is_empty() || name.len() > 128 || name.starts_with('.') || !name.chars().all(allowed) {
        return Err(format!(
            "\"{}\" cannot name an output folder: use 1 to 128 letters, digits, '.', '-' or '_', \
             not starting with '.'",
            name.escape_debug()
        ));
    }
    Ok(())
}

fn too_large(len: u64, limit: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        format!(
            "{len} bytes, more than the {limit}-byte limit on a file read whole \
             ({MAX_FILE_ENV} raises it)"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_files_past_the_limit_are_refused_before_reading() {
        let dir = tempfile_dir("limits");
        let file = dir.join("a.toml");
        std::fs::write(&file, b"name = \"x\"\n").expect("write");
        assert_eq!(
            read_bytes_within(&file, 11).expect("fits"),
            b"name = \"x\"\n"
        );
        let e = read_bytes_within(&file, 10).expect_err("one byte over");
        assert!(
            e.to_string()
                .contains("11 bytes, more than the 10-byte limit"),
            "{e}"
        );
        assert!(e.to_string().contains(MAX_FILE_ENV), "{e}");
        for path in [Path::new("/dev/zero"), dir.as_path()] {
            let e = read_bytes_within(path, 1 << 30).expect_err("not a file");
            assert!(
                e.to_string().contains("not a regular file"),
                "{}: {e}",
                path.display()
            );
        }
        std::fs::write(&file, b"\xff\xfe").expect("write");
        assert!(
            read_text(&file)
                .expect_err("not text")
                .to_string()
                .contains("UTF-8")
        );
        // A stream past the limit stops there.
        let zeros = std::io::repeat(0);
        let e = read_to_end_within(zeros, 1 << 20).expect_err("endless");
        assert!(e.to_string().contains("more than 1 MiB"), "{e}");
        assert_eq!(read_to_end_within(&b"abc"[..], 3).expect("fits"), b"abc");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn an_atomic_write_replaces_the_file_whole_and_leaves_no_temporary() {
        let dir = tempfile_dir("atomic");
        let file = dir.join("report.json");
        write_atomic(&file, b"old").expect("write");
        write_atomic(&file, b"new and longer").expect("rewrite");
        assert_eq!(std::fs::read(&file).expect("read"), b"new and longer");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .expect("list")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names, ["report.json"]);
        // A folder that cannot take the file: an error, and no temporary left behind.
        let missing = dir.join("absent").join("x.json");
        assert!(write_atomic(&missing, b"x").is_err());
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn an_output_folder_is_claimed_only_when_it_is_new_empty_or_this_commands() {
        let dir = tempfile_dir("claims");
        let input = dir.join("corpus");
        std::fs::create_dir_all(&input).expect("dir");
        std::fs::write(input.join("manifest.json"), "{}").expect("write");
        let never = |_: &Path| false;
        let out = dir.join("a").join("b");
        claim_out_dir(&out, "slam", &[&input], &never).expect("new");
        assert_eq!(
            std::fs::read_to_string(out.join(OUT_MARK)).expect("mark"),
            "bindsim slam\n"
        );
        std::fs::write(out.join("report.json"), "{}").expect("write");
        claim_out_dir(&out, "slam", &[&input], &never).expect("its own");
        let e = claim_out_dir(&out, "train", &[], &never).expect_err("another's");
        assert!(e.contains("outputs of bindsim slam"), "{e}");
        for (bad, why) in [
            (input.clone(), "is (or holds) the input"),
            (dir.clone(), "is (or holds) the input"),
            (input.join("..").join("corpus"), "is (or holds) the input"),
            (Path::new("/").to_path_buf(), "filesystem root"),
            (input.join("manifest.json"), "is a file"),
        ] {
            let e = claim_out_dir(&bad, "slam", &[&input], &never).expect_err(why);
            assert!(e.contains(why), "{}: {e}", bad.display());
        }
        check_out_file(&dir.join("strip.png"), &[&input]).expect("beside the input");
        check_out_file(&input.join("strip.png"), &[&input]).expect("new, in the input");
        let manifest = input.join("manifest.json");
        for (bad, inputs, why) in [
            (&manifest, vec![&*input], "overwrite the input"),
            (&manifest, vec![&*manifest], "overwrite the input"),
            (&input, vec![], "is a folder"),
        ] {
            let e = check_out_file(bad, &inputs).expect_err(why);
            assert!(e.contains(why), "{}: {e}", bad.display());
        }
        let foreign = dir.join("foreign");
        std::fs::create_dir_all(&foreign).expect("dir");
        std::fs::write(foreign.join("thesis.tex"), "x").expect("write");
        let e = claim_out_dir(&foreign, "slam", &[], &never).expect_err("foreign");
        assert!(e.contains("did not write"), "{e}");
        let earlier = |p: &Path| p.ends_with("thesis.tex");
        claim_out_dir(&foreign, "slam", &[], &earlier).expect("recognised");
        assert_eq!(
            std::fs::read_to_string(foreign.join("thesis.tex")).expect("kept"),
            "x"
        );
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn names_that_could_leave_an_output_folder_are_refused() {
        for good in ["loop-lidar-none", "a.b_c", "X1"] {
            check_file_name(good).expect(good);
        }
        for bad in [
            "", "..", ".", "../../x", "a/b", "a\\b", ".hidden", "a b", "é", "x\0",
        ] {
            assert!(check_file_name(bad).is_err(), "{bad:?}");
        }
        assert!(check_file_name(&"x".repeat(129)).is_err());
    }

    /// A folder of its own for the test `name` (the tests run at once).
    fn tempfile_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("bindsim-files-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        dir
    }
}
