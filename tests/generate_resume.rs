//! `bico generate` as a cluster job sees it: killed (SIGKILL) at arbitrary moments, many times,
//! then run to the end, the folder is byte-identical to one uninterrupted run and holds no
//! temporary file; a rerun that differs (seed, backend) is refused with exit 2 and changes no
//! byte of the folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const RECIPE: &str = r#"
name = "kill-test"
frames = 96
seed = 5
frames_per_scene = 12
[camera]
cam_K = [140.0, 0.0, 79.5, 0.0, 140.0, 59.5, 0.0, 0.0, 1.0]
width = 160
height = 120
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

fn generate(recipe: &Path, out: &Path, backend: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bico"));
    c.arg("generate")
        .arg("--recipe")
        .arg(recipe)
        .arg("--out")
        .arg(out)
        .args(["--backend", backend, "--jobs", "2"])
        .args(extra)
        .stdout(Stdio::null());
    c
}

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
    walk(root, root, &mut m);
    m
}

fn assert_same(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>, what: &str) {
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: different file sets"
    );
    for (k, v) in a {
        assert!(v == &b[k], "{what}: {} differs", k.display());
    }
}

/// Frames recorded as finished in the manifest (complete lines).
fn frames_done(out: &Path) -> usize {
    std::fs::read_to_string(out.join(".bico_job/shard-0-of-1.frames"))
        .map(|t| t.matches('\n').count())
        .unwrap_or(0)
}

#[test]
fn generate_killed_many_times_resumes_to_the_same_bytes_and_refuses_other_runs() {
    let d = tempfile::tempdir().unwrap();
    let recipe = d.path().join("kill.toml");
    std::fs::write(&recipe, RECIPE).unwrap();
    let (whole, killed) = (d.path().join("whole"), d.path().join("killed"));

    let t0 = Instant::now();
    let st = generate(&recipe, &whole, "cpu", &[]).status().unwrap();
    assert!(st.success(), "uninterrupted run: {st}");
    let full_run = t0.elapsed();
    let want = files(&whole);

    // Kill up to twelve times, then let it finish. Even kills land at pseudo-random moments within
    // the first half of a full run's time (a fixed LCG, so that a failure replays the same
    // schedule): on a fast machine many fall in start-up and exercise the clean-up of
    // temporaries. Odd kills wait until the resumed run has committed a frame beyond what was
    // there and strike at once: a run that committed only at its end would finish first.
    let mut state: u64 = 0x2545_F491_4F6C_DD1D;
    let mut done = Vec::new();
    let mut kills = 0;
    let mut progress_kills = 0;
    loop {
        let before = frames_done(&killed);
        let mut child = generate(&recipe, &killed, "cpu", &[])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        if kills >= 12 {
            let st = child.wait().unwrap();
            assert!(st.success(), "final run: {st}");
            break;
        }
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let frac = (state >> 11) as f64 / (1u64 << 53) as f64;
        let start = Instant::now();
        let mut deadline = start + full_run.mul_f64(0.5 * frac);
        let wait_for_progress = kills % 2 == 1;
        let mut exited = None;
        loop {
            if let Some(st) = child.try_wait().unwrap() {
                exited = Some(st);
                break;
            }
            if wait_for_progress {
                if frames_done(&killed) > before {
                    deadline = Instant::now();
                    break;
                }
                assert!(
                    start.elapsed() < Duration::from_secs(120),
                    "a resumed run committed no frame in 120 s"
                );
            } else if Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        while exited.is_none() && Instant::now() < deadline {
            exited = child.try_wait().unwrap();
            std::thread::sleep(Duration::from_millis(2));
        }
        if let Some(st) = exited {
            assert!(st.success(), "a resumed run failed: {st}");
            break;
        }
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        progress_kills += usize::from(wait_for_progress);
        done.push(frames_done(&killed));
    }
    eprintln!(
        "full run {:.2} s; {kills} kills, frames committed after each: {done:?}",
        full_run.as_secs_f64()
    );
    assert!(
        progress_kills >= 2,
        "only {progress_kills} runs were killed after committing a frame and before finishing \
         ({kills} kills): frames are not committed as they finish ({done:?})"
    );
    assert!(
        done.windows(2).all(|w| w[1] >= w[0]),
        "committed frames went down: {done:?}"
    );
    let got = files(&killed);
    let debris: Vec<_> = got
        .keys()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".bico-tmp-"))
        })
        .collect();
    assert!(debris.is_empty(), "temporaries left: {debris:?}");
    assert_same(
        &want,
        &got,
        &format!("after {kills} kills ({done:?} frames committed)"),
    );

    // A rerun with another seed or backend is refused (exit 2), says why, and changes nothing.
    for (backend, extra, says) in [
        ("cpu", &["--seed", "6"][..], "seed 6"),
        (
            "raster",
            &[][..],
            "backend: this folder was rendered with `cpu",
        ),
    ] {
        let out = generate(&recipe, &killed, backend, extra).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.contains(says), "{extra:?}: {stderr}");
        assert_same(
            &want,
            &files(&killed),
            &format!("after the refused {extra:?}"),
        );
    }
}
