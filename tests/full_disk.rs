//! `bico generate` onto a full disk (issue 18): the run must stop with a clear error that names
//! the file it could not write (no panic), must lose nothing it had already written, and a
//! rerun of the same command once there is room again must finish the dataset so that it is
//! byte-identical to an uninterrupted run and passes `bico validate`.
//!
//! The small disk is a size-limited tmpfs mounted inside a private mount namespace made by
//! `unshare -rm` (a user namespace, so no root is needed where unprivileged user namespaces are
//! allowed; as root it works too). The first run, the copy of what it left, the remount with
//! more room and the resumed run all happen inside that one namespace. Where `unshare` or the
//! mount is not available, the test says why on stderr and passes without checking anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const RECIPE: &str = r#"
name = "full-disk"
frames = 12
seed = 3
frames_per_scene = 5
[camera]
cam_K = [80.0, 0.0, 39.5, 0.0, 80.0, 29.5, 0.0, 0.0, 1.0]
width = 80
height = 60
[[objects]]
object = "soup_can"
[[objects]]
object = "mug"
[compose]
instances = [2, 2]
distractors = [0, 1]
[[sensor.depth]]
model = "gaussian"
"#;

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), bytes);
            }
        }
    }
    let mut m = BTreeMap::new();
    if root.exists() {
        walk(root, root, &mut m);
    }
    m
}

/// Bytes a file takes on tmpfs: whole 4 KiB pages.
fn pages(n: usize) -> usize {
    n.div_ceil(4096) * 4096
}

/// Why a size-limited tmpfs cannot be had here, or `None` when it can.
fn no_small_disk(probe: &Path) -> Option<String> {
    if !cfg!(target_os = "linux") {
        return Some("not Linux (needs tmpfs and mount namespaces)".into());
    }
    let script = format!(
        "mount -t tmpfs -o size=64k tmpfs '{p}' && touch '{p}/x'",
        p = probe.display()
    );
    match Command::new("unshare")
        .args(["-rm", "sh", "-c", &script])
        .output()
    {
        Err(e) => Some(format!("cannot run `unshare`: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "`unshare -rm` + `mount -t tmpfs` failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    }
}

#[test]
fn generate_onto_a_full_disk_fails_clearly_keeps_its_frames_and_resumes() {
    let d = tempfile::tempdir().unwrap();
    let mnt = d.path().join("mnt");
    std::fs::create_dir_all(&mnt).unwrap();
    if let Some(why) = no_small_disk(&mnt) {
        bico_dataset::test_skip::skip(
            bico_dataset::test_skip::Need::Platform,
            &format!("the full-disk test: {why}"),
        );
        return;
    }
    let bico = env!("CARGO_BIN_EXE_bico");
    let recipe = d.path().join("full.toml");
    std::fs::write(&recipe, RECIPE).unwrap();

    // The uninterrupted reference run on the roomy disk.
    let whole = d.path().join("whole");
    let st = Command::new(bico)
        .args(["generate", "--backend", "raster", "--jobs", "2", "--recipe"])
        .arg(&recipe)
        .arg("--out")
        .arg(&whole)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let want = files(&whole);
    // Room for everything outside the split folder and about half of the frames, so that the
    // disk fills in the middle of the frames.
    let (frames, rest): (Vec<_>, Vec<_>) = want
        .iter()
        .partition(|(p, _)| p.starts_with("train_pbr") || p.starts_with("test"));
    assert!(!frames.is_empty(), "no split folder in {:?}", want.keys());
    let frame_bytes: usize = frames.iter().map(|(_, b)| pages(b.len())).sum();
    let rest_bytes: usize = rest.iter().map(|(_, b)| pages(b.len())).sum();
    let limit = pages(rest_bytes + frame_bytes / 2);

    let logs = d.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let run = |n: u32| {
        format!(
            "'{bico}' generate --backend raster --jobs 2 --recipe '{r}' --out '{m}/ds' \
             >'{l}/out{n}' 2>'{l}/err{n}'; echo $? >'{l}/rc{n}'",
            r = recipe.display(),
            m = mnt.display(),
            l = logs.display(),
        )
    };
    let script = format!(
        "set -u\n\
         mount -t tmpfs -o size={limit} tmpfs '{m}' || exit 90\n\
         {run1}\n\
         cp -a '{m}/ds' '{l}/partial' 2>/dev/null || mkdir '{l}/partial'\n\
         mount -o remount,size=64m '{m}' || exit 91\n\
         {run2}\n\
         cp -a '{m}/ds' '{l}/final'\n",
        m = mnt.display(),
        l = logs.display(),
        run1 = run(1),
        run2 = run(2),
    );
    let o = Command::new("unshare")
        .args(["-rm", "sh", "-c", &script])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "namespace script failed ({}): {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let read = |n: &str| std::fs::read_to_string(logs.join(n)).unwrap();
    let (rc1, err1) = (read("rc1").trim().to_string(), read("err1"));
    eprintln!(
        "tmpfs of {limit} bytes for a dataset of {} bytes; first run exit {rc1}:\n{err1}",
        rest_bytes + frame_bytes
    );

    // The first run: a clear error naming a file of the dataset, no panic.
    assert_ne!(rc1, "0", "the run on the full disk succeeded: {err1}");
    assert_ne!(rc1, "101", "panic: {err1}");
    assert!(!err1.contains("panicked"), "panic: {err1}");
    assert!(
        err1.contains("No space left on device"),
        "the error does not say the disk is full: {err1}"
    );
    let ds_prefix = format!("{}/ds/", mnt.display());
    assert!(
        err1.lines()
            .any(|l| l.contains(&ds_prefix) && l.contains("No space left on device")),
        "the error does not name the file it could not write: {err1}"
    );

    // Nothing already written is lost or wrong: every file the failed run left is, byte for
    // byte, the reference's (the job's progress files aside), and it left no temporary file.
    let partial = files(&logs.join("partial"));
    let debris: Vec<_> = partial
        .keys()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".bico-tmp-"))
        })
        .collect();
    assert!(
        debris.is_empty(),
        "temporaries left by the failed run: {debris:?}"
    );
    let mut kept_frames = 0;
    for (p, b) in &partial {
        if p.starts_with(".bico_job") {
            continue;
        }
        let w = want
            .get(p)
            .unwrap_or_else(|| panic!("{} is not in the reference dataset", p.display()));
        assert!(w == b, "{} differs from the reference", p.display());
        if p.components().any(|c| c.as_os_str() == "rgb") {
            kept_frames += 1;
        }
    }
    eprintln!(
        "the failed run left {} files ({kept_frames} RGB frames)",
        partial.len()
    );
    assert!(
        kept_frames > 0,
        "the disk filled before any frame was written (limit {limit} bytes): the test checks \
         nothing about frames; {err1}"
    );

    // With room again, the same command finishes the dataset: the bytes of an uninterrupted
    // run, and `bico validate` finds nothing wrong.
    let (rc2, err2) = (read("rc2").trim().to_string(), read("err2"));
    assert_eq!(rc2, "0", "the resumed run failed: {err2}");
    let fin = logs.join("final");
    let got = files(&fin);
    assert_eq!(
        want.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>(),
        "resumed dataset: different file sets"
    );
    for (k, v) in &want {
        assert!(v == &got[k], "resumed dataset: {} differs", k.display());
    }
    let v = Command::new(bico)
        .args(["validate", "--data"])
        .arg(&fin)
        .output()
        .unwrap();
    assert!(
        v.status.success(),
        "validate: {}{}",
        String::from_utf8_lossy(&v.stdout),
        String::from_utf8_lossy(&v.stderr)
    );
}
