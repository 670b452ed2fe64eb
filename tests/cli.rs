//! Command-line behaviour that needs the built binary: a closed output pipe, the old flag
//! spellings, refused enum values, the documented exit statuses.

use std::process::{Command, Stdio};

#[test]
fn a_closed_stdout_pipe_ends_the_process_quietly() {
    // The read end is closed before the child starts, so its first write fails with EPIPE.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_bico"))
        .args(["bench", "solver", "--reps", "1"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");
}

fn bico(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bico"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn an_old_spelling_runs_the_same_command_as_the_new_one() {
    // An empty folder is no BOP dataset: validate lists the same problems and exit status for
    // the former positional as for --data; score fails the same way with --dataset as --data.
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().to_str().unwrap();
    let csv = dir.path().join("missing.csv");
    let csv = csv.to_str().unwrap();
    for (old, new) in [
        (vec!["validate", ds], vec!["validate", "--data", ds]),
        (
            vec!["score", "--dataset", ds, "--results", csv],
            vec!["score", "--data", ds, "--results", csv],
        ),
    ] {
        let (o, n) = (bico(&old), bico(&new));
        assert_eq!(o.status.code(), n.status.code(), "{old:?} vs {new:?}");
        assert_eq!(o.stdout, n.stdout, "{old:?} vs {new:?}");
        assert_eq!(o.stderr, n.stderr, "{old:?} vs {new:?}");
        assert_ne!(n.status.code(), Some(0), "{new:?} accepted an empty folder");
    }
}

#[test]
fn an_unknown_enum_value_is_refused_with_the_valid_ones() {
    let o = bico(&[
        "generate",
        "--recipe",
        "r.toml",
        "--out",
        "o",
        "--backend",
        "vulkan",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("invalid value 'vulkan' for '--backend <BACKEND>'")
            && stderr.contains("[possible values: auto, wgpu, cpu, raster]"),
        "{stderr}"
    );
}

#[test]
fn the_help_documents_the_exit_statuses() {
    let o = bico(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("Exit status:") && text.contains("101"),
        "{text}"
    );
}

#[test]
fn bench_score_bop19_runs_on_built_in_objects() {
    // A tiny workload: 12 estimates on 2 generated frames of the built-in objects (no real
    // models in CI); the figures and the time line are printed, the work folder is kept.
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bico"))
        .args(["bench", "score-bop19", "--estimates", "12", "--work"])
        .arg(dir.path())
        .env_remove("BICO_REAL_DATA")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stderr.contains("built-in"), "{stderr}");
    assert!(stdout.contains("12 estimates written"), "{stdout}");
    assert!(stdout.contains("bop19 score seconds:"), "{stdout}");
    // Perturbed ground truth (up to 30 degrees and 3 cm): the pooled AR, AR_VSD, AR_MSSD and
    // AR_MSPD are each strictly between 0 and 100 percent.
    let all: Vec<f64> = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("ALL"))
        .unwrap_or_else(|| panic!("no ALL row: {stdout}"))
        .split_whitespace()
        .skip(1)
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(all.len(), 4, "{stdout}");
    assert!(all.iter().all(|&a| a > 0.0 && a < 100.0), "{stdout}");
    assert!(stdout.contains("12 of 12 estimates evaluated"), "{stdout}");
    assert!(dir.path().join("bench-bop19_test.csv").is_file());
    assert!(dir.path().join("data/test").is_dir());
}
