//! The resume manifest of a job: which global frame indices are finished (images written and
//! scene JSONs flushed), one decimal index per line, appended and synced after every flush,
//! plus a header file fingerprinting the recipe and the shard so that a rerun with other
//! settings into the same folder is refused instead of mixing two datasets.
//!
//! Files live in `<out>/.bico_job/` (dot-folders are not splits for BOP readers). A torn last
//! line (a kill during an append) is ignored. This module never writes dataset files.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::JobError;

/// The manifest of one shard of a job.
#[derive(Debug)]
pub struct Manifest {
    path: PathBuf,
    done: BTreeSet<u64>,
    file: std::fs::File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> JobError + '_ {
    move |source| JobError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Manifest {
    /// Opens (or creates) the manifest of shard `name` under `out`, checking that `header`
    /// (a fingerprint of recipe and shard) matches the one stored by an earlier run.
    pub fn open(out: &Path, name: &str, header: &str) -> Result<Manifest, JobError> {
        let dir = out.join(".bico_job");
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let head = dir.join(format!("{name}.json"));
        if head.is_file() {
            let old = std::fs::read_to_string(&head).map_err(io(&head))?;
            if old != header {
                return Err(JobError::Mismatch {
                    path: head,
                    problem: "this folder was generated with another recipe, seed, frame count or shard; use a new --out or delete the folder".into(),
                });
            }
        } else {
            bico_dataset::io::write_atomic(&head, header.as_bytes()).map_err(io(&head))?;
        }
        let path = dir.join(format!("{name}.frames"));
        let mut done = BTreeSet::new();
        if path.is_file() {
            let text = std::fs::read_to_string(&path).map_err(io(&path))?;
            let complete = text.rfind('\n').map_or("", |i| &text[..i]);
            for (n, line) in complete.lines().enumerate() {
                let k: u64 = line.trim().parse().map_err(|_| JobError::Mismatch {
                    path: path.clone(),
                    problem: format!("line {} is not a frame index: {line:?}", n + 1),
                })?;
                done.insert(k);
            }
            // Drop a torn tail so later appends start on a fresh line.
            if complete.len() + 1 != text.len() && !text.is_empty() {
                let keep = if complete.is_empty() {
                    String::new()
                } else {
                    format!("{complete}\n")
                };
                bico_dataset::io::write_atomic(&path, keep.as_bytes()).map_err(io(&path))?;
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Manifest { path, done, file })
    }

    /// Whether frame `k` is finished.
    pub fn is_done(&self, k: u64) -> bool {
        self.done.contains(&k)
    }

    /// Number of finished frames.
    pub fn len(&self) -> usize {
        self.done.len()
    }

    /// True when no frame is finished.
    pub fn is_empty(&self) -> bool {
        self.done.is_empty()
    }

    /// Records frames as finished (call only after their scene JSONs are flushed); synced.
    pub fn append(&mut self, frames: &[u64]) -> Result<(), JobError> {
        if frames.is_empty() {
            return Ok(());
        }
        let mut s = String::new();
        for k in frames {
            s.push_str(&format!("{k}\n"));
            self.done.insert(*k);
        }
        self.file.write_all(s.as_bytes()).map_err(io(&self.path))?;
        self.file.sync_data().map_err(io(&self.path))
    }

    /// Rewrites the manifest sorted (atomically), so its bytes do not depend on the order in
    /// which worker threads finished frames.
    pub fn compact(&mut self) -> Result<(), JobError> {
        let s: String = self.done.iter().map(|k| format!("{k}\n")).collect();
        bico_dataset::io::write_atomic(&self.path, s.as_bytes()).map_err(io(&self.path))?;
        self.file = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(io(&self.path))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_survive_reopen_and_torn_tail_is_dropped() {
        let d = tempfile::tempdir().unwrap();
        {
            let mut m = Manifest::open(d.path(), "s", "h1").unwrap();
            m.append(&[3, 1]).unwrap();
        }
        let f = d.path().join(".bico_job/s.frames");
        let mut text = std::fs::read_to_string(&f).unwrap();
        text.push('4'); // torn append
        std::fs::write(&f, text).unwrap();
        let mut m = Manifest::open(d.path(), "s", "h1").unwrap();
        assert!(m.is_done(1) && m.is_done(3) && !m.is_done(4));
        assert_eq!(m.len(), 2);
        m.append(&[2]).unwrap();
        m.compact().unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "1\n2\n3\n");
        let e = Manifest::open(d.path(), "s", "h2").unwrap_err().to_string();
        assert!(e.contains("s.json") && e.contains("another recipe"), "{e}");
    }
}
