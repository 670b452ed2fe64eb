//! Small file helpers shared by every writer: atomic writes, so an interrupted run leaves only
//! whole files behind, and the removal of the temporaries a killed writer left; and the one
//! reading of `/proc` every benchmark shares (the process's peak memory).

use std::io::Write;
use std::path::Path;

/// The name prefix of the temporary files [`write_atomic`] creates beside their target.
pub const TMP_PREFIX: &str = ".bico-tmp-";

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed and
/// synced, then renamed over `path`. Parent folders are created. On error nothing at `path`
/// changes.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(TMP_PREFIX);
    // tempfile creates 0600 files; a dataset is shared, so ask for what `File::create` gives
    // (0666 less the umask, which the kernel applies at creation).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let mut tmp = builder.tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Removes the temporaries of [`write_atomic`] (regular files named [`TMP_PREFIX`]`*`) that a
/// killed process left in `dir`, and with `recursive` in its subfolders (symbolic links are
/// neither followed nor removed). Only files last modified at least `min_age` ago are removed
/// (`Duration::ZERO`: all), so that a caller can spare those another live process may still be
/// writing. A missing `dir` is not an error. Returns the paths removed.
pub fn remove_temporaries(
    dir: &Path,
    recursive: bool,
    min_age: std::time::Duration,
) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut removed = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(removed),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        let kind = entry.file_type()?;
        let path = entry.path();
        if kind.is_dir() {
            if recursive {
                removed.extend(remove_temporaries(&path, true, min_age)?);
            }
            continue;
        }
        if !kind.is_file() || !entry.file_name().to_string_lossy().starts_with(TMP_PREFIX) {
            continue;
        }
        if !min_age.is_zero() {
            let age = entry
                .metadata()?
                .modified()
                .ok()
                .and_then(|t| t.elapsed().ok())
                .unwrap_or_default();
            if age < min_age {
                continue;
            }
        }
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            // Renamed or removed meanwhile by its writer.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(removed)
}

/// Peak resident memory of this process so far (VmHWM of `/proc/self/status`), in MiB; `None`
/// where that file is unavailable (not Linux). Benchmarks print it; nothing decides on it.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a/b/c.txt");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let leftovers: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            leftovers.len(),
            1,
            "temporary files left behind: {leftovers:?}"
        );
    }

    #[cfg(unix)]
    #[test]
    fn atomic_writes_get_the_umask_mode_of_a_plain_create() {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let plain = d.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let atomic = d.path().join("atomic");
        write_atomic(&atomic, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        // Under the usual umask 022 this is 0644 (tempfile alone would give 0600).
        assert_eq!(mode(&atomic), mode(&plain));
    }

    #[test]
    fn stale_temporaries_are_removed_and_nothing_else() {
        let d = tempfile::tempdir().unwrap();
        let sub = d.path().join("a/mask");
        std::fs::create_dir_all(&sub).unwrap();
        for p in [
            d.path().join(".bico-tmp-x1"),
            sub.join(".bico-tmp-y2"),
            sub.join("000000_000000.png"),
            d.path().join("bico-tmp-not-ours"),
        ] {
            std::fs::write(p, b"x").unwrap();
        }
        std::fs::create_dir(d.path().join(".bico-tmp-dir")).unwrap();
        let zero = std::time::Duration::ZERO;
        let flat = remove_temporaries(d.path(), false, zero).unwrap();
        assert_eq!(flat, vec![d.path().join(".bico-tmp-x1")]);
        assert!(sub.join(".bico-tmp-y2").is_file());
        // Too young for a minimum age of an hour.
        let hour = std::time::Duration::from_secs(3600);
        assert!(remove_temporaries(d.path(), true, hour).unwrap().is_empty());
        let deep = remove_temporaries(d.path(), true, zero).unwrap();
        assert_eq!(deep, vec![sub.join(".bico-tmp-y2")]);
        assert!(sub.join("000000_000000.png").is_file());
        assert!(d.path().join("bico-tmp-not-ours").is_file());
        assert!(d.path().join(".bico-tmp-dir").is_dir());
        assert!(remove_temporaries(&d.path().join("missing"), true, zero)
            .unwrap()
            .is_empty());
    }
}
