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
        let dir = tempfile_dir();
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
        let dir = tempfile_dir().join("atomic");
        std::fs::create_dir_all(&dir).expect("dir");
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

    fn tempfile_dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("bindsim-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        dir
    }
}
