//! `bico score --protocol bop19` against figures the BOP toolkit printed for the same dataset
//! and results files (tests/oracle/expected_bop19.json, made by
//! scripts/bop_oracle/bop19_oracle.py; the toolkit commit is in the file).
//!
//! * The real LM-O / YCB-V / LineMOD frames: only when `BICO_REAL_DATA` names the folder that
//!   holds `lmo/`, `ycbv/` and `lm/`; skipped with a message otherwise.
//! * A 4-frame generated split (scenes/tabletop.toml, raster backend): always, unless the
//!   generator's ground truth no longer matches the one the fixture was made on (then it is
//!   skipped with a message: rerun the oracle script to refresh the fixture).

use std::path::{Path, PathBuf};
use std::process::Command;

fn bico() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bico"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn expected() -> serde_json::Value {
    let text = std::fs::read_to_string(root().join("tests/oracle/expected_bop19.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Scores `results` on `dataset` and compares every average recall and every recall with the
/// fixture entry `want` to 1e-9 (the toolkit's figures are reproduced bit for bit today).
fn check(dataset: &Path, split: &str, results: &Path, want: &serde_json::Value, name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bop19.json");
    let out = bico()
        .args(["score", "--protocol", "bop19", "--split", split])
        .arg("--data")
        .arg(dataset)
        .arg("--results")
        .arg(results)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: bico score failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for kind in ["vsd", "mssd", "mspd"] {
        let Some(w) = want.get(kind) else {
            assert!(
                got[kind].is_null(),
                "{name}: {kind} computed without toolkit figure"
            );
            continue;
        };
        let (g, e) = (got[kind]["ar"].as_f64().unwrap(), w["ar"].as_f64().unwrap());
        assert!(
            (g - e).abs() <= 1e-9,
            "{name}: AR_{kind} {g} vs toolkit {e}"
        );
        let gr = got[kind]["recalls"].as_array().unwrap();
        let wr = w["recalls"].as_array().unwrap();
        assert_eq!(gr.len(), wr.len(), "{name}: {kind} threshold count");
        for (i, (a, b)) in gr.iter().zip(wr).enumerate() {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!(
                (a - b).abs() <= 1e-9,
                "{name}: {kind} recall {i}: {a} vs {b}"
            );
        }
    }
    if let Some(ar) = want.get("ar") {
        let (g, e) = (got["ar"].as_f64().unwrap(), ar.as_f64().unwrap());
        assert!((g - e).abs() <= 1e-9, "{name}: AR {g} vs toolkit {e}");
    }
    println!("{name}: BOP19 figures equal the toolkit's");
}

#[test]
fn bop19_matches_toolkit_on_real_frames() {
    let Some(real) = bico_dataset::real_data_dir() else {
        return;
    };
    let exp = expected();
    for name in ["ycbv", "lm", "lmo"] {
        check(
            &real.join(name),
            "test",
            &root().join(format!("tests/oracle/est_{name}.csv")),
            &exp["sets"][name],
            name,
        );
    }
}

#[test]
fn bop19_matches_toolkit_on_a_generated_split() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("gen");
    let out = bico()
        .args([
            "generate",
            "--frames",
            "4",
            "--backend",
            "raster",
            "--jobs",
            "1",
        ])
        .arg("--recipe")
        .arg(root().join("scenes/tabletop.toml"))
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "generate failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let exp = expected();
    let want = &exp["sets"]["gen"];
    let gt = std::fs::read(data.join("train_pbr/000000/scene_gt.json")).unwrap();
    let hash = format!("{:016x}", fnv1a64(&gt));
    assert_eq!(
        hash,
        want["scene_gt_fnv1a64"].as_str().unwrap(),
        "the generator's ground truth changed (scene_gt.json fnv1a64 {hash}): the toolkit's \
         figures no longer apply; refresh tests/oracle/est_gen.csv and expected_bop19.json with \
         scripts/bop_oracle/"
    );
    check(
        &data,
        "train_pbr",
        &root().join("tests/oracle/est_gen.csv"),
        want,
        "generated",
    );
}
