//! How every file of Astra-MPC is written: [`write_atomic`]. A reader never sees a partly
//! written file, and a failed write (a full disk, a folder that is not there) leaves the file
//! that was there intact and no temporary file behind.
//!
//! ```
//! let dir = std::env::temp_dir().join(format!("astra-fs-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let path = dir.join("result.json");
//! astra_fs::write_atomic(&path, b"{\"ok\": true}\n")?;
//! assert_eq!(std::fs::read(&path)?, b"{\"ok\": true}\n");
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), std::io::Error>(())
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The files (not folders) of folder `dir` whose names end in `.EXT` (`ext` without the dot), sorted by
/// path: how datasets' episode files and result folders are listed. An unreadable folder or
/// entry is an error, not a shorter list.
pub fn files_with_extension(dir: &Path, ext: &str) -> std::io::Result<Vec<PathBuf>> {
    let mut files = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<PathBuf>>>()?;
    files.retain(|p| p.extension().is_some_and(|e| e == ext) && p.is_file());
    files.sort();
    Ok(files)
}

/// The most bytes [`read_text`] reads: 64 MiB, far more than any suite, catalogue or scene.
pub const MAX_TEXT_BYTES: u64 = 64 << 20;

/// The most bytes a binary file may have for [`read_bytes`] where its reader sets no smaller
/// bound: 1 GiB (meshes, checkpoint weights, journals are megabytes).
pub const MAX_DATA_BYTES: u64 = 1 << 30;

/// Reads the UTF-8 text file `path` whole, refusing what is not a regular file (a device such
/// as `/dev/zero`, a folder, a FIFO: they would be read for ever or not at all) and files over
/// [`MAX_TEXT_BYTES`]: how every text file a user or another file names is read (suites, their
/// `include`s and catalogues, URDFs and sidecars, configs, vocabularies, result files), so a
/// path can neither hang the program nor make it reserve gigabytes.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_bytes(path, MAX_TEXT_BYTES)?).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "stream did not contain valid UTF-8",
        )
    })
}

/// Reads the file `path` whole, as [`read_text`] does (regular files only) and refusing files
/// over `max` bytes (e.g. [`MAX_DATA_BYTES`]): binary files other files name (a URDF's
/// meshes) and the ones users name (checkpoint weights, journals).
pub fn read_bytes(path: &Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "not a regular file"));
    }
    let too_big = || {
        Error::new(
            ErrorKind::InvalidData,
            if max >= 1 << 20 {
                format!("larger than the {} MiB such a file may have", max >> 20)
            } else {
                format!("larger than the {max} bytes such a file may have")
            },
        )
    };
    if meta.len() > max {
        return Err(too_big());
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)?
        .take(max.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(too_big());
    }
    Ok(bytes)
}

/// Writes `bytes` to `path` whole or not at all: into a temporary file in the same folder
/// (`.NAME.tmp.PID.N`), flushed to disk (`fsync`), then renamed over `path`, and the folder
/// synced so that the rename itself survives a crash. On any error the temporary file is
/// removed and what was at `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// [`write_atomic`] with the temporary file's contents written by `write` (tests inject a
/// failing writer through it).
fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{} names no file", path.display()),
            )
        })?;
    let tmp: PathBuf = dir.join(format!(
        ".{name}.tmp.{}.{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        write(&mut f)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    // Best effort: some file systems cannot open or sync a folder.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    /// A regular file reads whole; a device, a folder and a missing file are errors, at once.
    #[test]
    fn read_text_reads_regular_files_only() {
        let dir = std::env::temp_dir().join(format!("astra-fs-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.toml");
        std::fs::write(&f, "name = \"a\"\n").unwrap();
        assert_eq!(super::read_text(&f).unwrap(), "name = \"a\"\n");
        for p in [Path::new("/dev/zero"), dir.as_path()] {
            let e = super::read_text(p).expect_err("not a regular file");
            assert_eq!(e.to_string(), "not a regular file", "{}", p.display());
        }
        assert!(super::read_text(&dir.join("missing.toml")).is_err());
        // Bytes: the same refusals, and a bound of the caller's.
        assert_eq!(super::read_bytes(&f, 11).unwrap(), b"name = \"a\"\n");
        let e = super::read_bytes(&f, 10).expect_err("11 bytes");
        assert_eq!(
            e.to_string(),
            "larger than the 10 bytes such a file may have"
        );
        for p in [Path::new("/dev/zero"), dir.as_path()] {
            let e = super::read_bytes(p, super::MAX_DATA_BYTES).expect_err("not a file");
            assert_eq!(e.to_string(), "not a regular file", "{}", p.display());
        }
        std::fs::write(&f, [0xff, 0xfe]).unwrap();
        let e = super::read_text(&f).expect_err("not UTF-8");
        assert_eq!(e.to_string(), "stream did not contain valid UTF-8");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("astra-fs-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(d: &Path) -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp."))
            .collect()
    }

    #[test]
    fn files_with_an_extension_are_listed_sorted_and_a_missing_folder_is_an_error() {
        let d = dir("list");
        for n in [
            "000002.json",
            "000000.json",
            "notes.txt",
            "000001.json",
            "json",
        ] {
            std::fs::write(d.join(n), "x").unwrap();
        }
        std::fs::create_dir_all(d.join("folder.json")).unwrap();
        let names: Vec<String> = files_with_extension(&d, "json")
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["000000.json", "000001.json", "000002.json"]);
        assert!(files_with_extension(&d.join("absent"), "json").is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_file_is_replaced_whole_and_nothing_is_left_behind() {
        let d = dir("replace");
        let p = d.join("a.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second, longer").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second, longer");
        assert!(leftovers(&d).is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A rename that fails (the path is a folder) leaves the folder as it was and no
    /// temporary file; a folder that is not there is an error too.
    #[test]
    fn a_failed_write_keeps_what_was_there() {
        let d = dir("fail");
        let target = d.join("taken");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("inside"), b"kept").unwrap();
        assert!(write_atomic(&target, b"new").is_err());
        assert_eq!(std::fs::read(target.join("inside")).unwrap(), b"kept");
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        assert!(write_atomic(&d.join("no/such/folder/x"), b"x").is_err());
        assert!(write_atomic(Path::new("/"), b"x").is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A disk that fills up half-way through the write: the error is the writer's
    /// (`StorageFull`), the previous file is intact and no temporary file is left. Injected
    /// here; `a_full_tmpfs_keeps_what_was_there` does it with a real full file system where
    /// the machine lets a test mount one.
    #[test]
    fn a_full_disk_keeps_what_was_there() {
        let d = dir("full");
        let p = d.join("results.json");
        write_atomic(&p, b"the old results").unwrap();
        let e = write_atomic_with(&p, |f| {
            f.write_all(b"half of the new")?;
            Err(std::io::Error::from(std::io::ErrorKind::StorageFull))
        })
        .unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::StorageFull);
        assert_eq!(std::fs::read(&p).unwrap(), b"the old results");
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        let _ = std::fs::remove_dir_all(&d);
    }

    /// The same on a real 64 KiB tmpfs (Linux, where the test may mount one: as root in a
    /// container that allows it); elsewhere it says why it did not run.
    #[test]
    fn a_full_tmpfs_keeps_what_was_there() {
        let d = dir("tmpfs");
        let mounted = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
            .arg(&d)
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !mounted {
            eprintln!("no tmpfs could be mounted here: the injected test covers a full disk");
            let _ = std::fs::remove_dir_all(&d);
            return;
        }
        let p = d.join("results.json");
        let outcome = std::panic::catch_unwind(|| {
            write_atomic(&p, b"the old results").unwrap();
            let e = write_atomic(&p, &vec![7u8; 256 * 1024]).unwrap_err();
            assert_eq!(e.raw_os_error(), Some(28), "ENOSPC expected: {e}");
            assert_eq!(std::fs::read(&p).unwrap(), b"the old results");
            assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        });
        let _ = std::process::Command::new("umount").arg(&d).status();
        let _ = std::fs::remove_dir_all(&d);
        if let Err(e) = outcome {
            std::panic::resume_unwind(e);
        }
    }
}
