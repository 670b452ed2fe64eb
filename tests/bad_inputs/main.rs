//! Inputs that used to give silently wrong results (issue 18): each must now be a non-zero exit
//! whose message names the file and the field, and must leave every existing file as it was.
//!
//! The dataset is a tiny one written here (one scene, two frames, a cube model); the real
//! frames are not needed. `catalogue` holds the table of bad inputs of every kind.

mod catalogue;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bico_dataset::bop::results::RESULTS_HEADER;
use bico_dataset::bop::{
    CameraJson, DatasetWriter, FrameData, GtInfo, GtInstance, ModelInfo, ModelsInfo, RgbFormat,
};
use bico_dataset::{DepthMap, Intrinsics, Mesh, Pose};
use glam::{DVec3, Vec3};
use image::{GrayImage, RgbImage};

fn bico(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bico"))
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// A 4 cm cube as a binary PLY, in millimetres.
fn write_cube(path: &Path) {
    let mut pos = Vec::new();
    for i in 0..8 {
        pos.push(Vec3::new(
            if i & 1 == 0 { -20.0 } else { 20.0 },
            if i & 2 == 0 { -20.0 } else { 20.0 },
            if i & 4 == 0 { -20.0 } else { 20.0 },
        ));
    }
    let faces: [[u32; 3]; 12] = [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let m = Mesh {
        positions: pos,
        indices: faces.to_vec(),
        ..Mesh::default()
    };
    m.write_ply(path, 1.0).unwrap();
}

/// One scene of two 16x12 frames, each with one instance of object 1 at z = 1 m.
fn make_dataset(root: &Path) {
    let k = Intrinsics::new(40.0, 40.0, 7.5, 5.5, 16, 12).unwrap();
    let mut w = DatasetWriter::create(root, "test").unwrap();
    w.write_camera_json(&CameraJson::from_intrinsics(&k, 1.0))
        .unwrap();
    let mut mi = ModelsInfo::new();
    mi.insert(
        1,
        ModelInfo {
            diameter: 69.28,
            min_x: -20.0,
            min_y: -20.0,
            min_z: -20.0,
            size_x: 40.0,
            size_y: 40.0,
            size_z: 40.0,
            symmetries_discrete: None,
            symmetries_continuous: None,
        },
    );
    w.write_models_info(&mi).unwrap();
    write_cube(&root.join("models/obj_000001.ply"));
    let rgb = RgbImage::new(16, 12);
    let mut depth = DepthMap::zeros(16, 12);
    depth.set(7, 5, 1.0);
    let mut m = GrayImage::new(16, 12);
    m.put_pixel(7, 5, image::Luma([255]));
    for im in [0, 1] {
        w.write_frame(
            1,
            im,
            FrameData {
                camera: k,
                depth_scale: 1.0,
                cam_w2c: None,
                gt: vec![GtInstance {
                    obj_id: 1,
                    pose: Pose::from_translation(DVec3::new(0.0, 0.0, 1.0)),
                }],
                gt_info: vec![GtInfo {
                    bbox_obj: [7, 5, 1, 1],
                    bbox_visib: [7, 5, 1, 1],
                    px_count_all: 1,
                    px_count_valid: 1,
                    px_count_visib: 1,
                    visib_fract: 1.0,
                }],
                rgb: &rgb,
                rgb_format: RgbFormat::Png,
                depth: Some(&depth),
                masks: vec![m.clone()],
                masks_visib: vec![m.clone()],
                bico: None,
            },
        )
        .unwrap();
    }
    w.finish().unwrap();
}

/// A results row for object 1; `x_mm` moves the estimate off the GT.
fn row(scene: u32, im: u32, obj: u32, score: f64, x_mm: f64, time: &str) -> String {
    format!("{scene},{im},{obj},{score},1 0 0 0 1 0 0 0 1,{x_mm} 0 1000,{time}\n")
}

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    data: PathBuf,
    json: PathBuf,
}

/// A dataset and an existing `scores.json` (which a refused run must not touch).
fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let data = root.join("ds");
    make_dataset(&data);
    let json = root.join("scores.json");
    std::fs::write(&json, "{\"earlier\": true}\n").unwrap();
    Fixture {
        _dir: dir,
        root,
        data,
        json,
    }
}

impl Fixture {
    fn results(&self, name: &str, body: &str) -> PathBuf {
        let p = self.root.join(name);
        std::fs::write(&p, body).unwrap();
        p
    }

    fn score(&self, results: &Path, extra: &[&str]) -> Output {
        let mut args = vec![
            "score",
            "--dataset",
            self.data.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--json",
            self.json.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        bico(&args)
    }

    /// Runs `bico score` expecting a refusal that leaves every file as it was.
    fn refused(&self, results: &Path, want: &[&str]) {
        let before = snapshot(&self.root);
        let o = self.score(results, &[]);
        let t = text(&o);
        assert_ne!(o.status.code(), Some(0), "{t}");
        for w in want {
            assert!(t.contains(w), "missing {w:?} in: {t}");
        }
        assert!(snapshot(&self.root) == before, "a file changed: {t}");
    }
}

#[test]
fn score_refuses_estimates_without_ground_truth_and_names_them() {
    let f = fixture();
    let body = format!(
        "{RESULTS_HEADER}\n{}{}{}",
        row(1, 0, 1, 0.9, 0.0, "0.1"),
        row(1, 0, 2, 0.9, 0.0, "0.1"),
        row(7, 3, 1, 0.9, 0.0, "0.1")
    );
    let r = f.results("r_missing.csv", &body);
    f.refused(
        &r,
        &[
            "r_missing.csv",
            "2 of 3 estimates",
            "line 3: scene_id 1 im_id 0 obj_id 2",
            "no GT instance of this obj_id",
            "line 4: scene_id 7 im_id 3 obj_id 1",
            "no ground truth for this scene_id and im_id",
        ],
    );
    // With the flag the others are scored and the skipped ones are listed in the JSON.
    let o = f.score(&r, &["--ignore-unscorable"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&f.json).unwrap()).unwrap();
    let lines: Vec<u64> = j["unscored"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["line"].as_u64().unwrap())
        .collect();
    assert_eq!(lines, vec![3, 4]);
}

#[test]
fn score_of_equal_scores_does_not_depend_on_row_order() {
    let f = fixture();
    // Two estimates of equal score for the one GT of image 0: one exact, one 50 mm off.
    let (good, bad) = (
        row(1, 0, 1, 0.5, 0.0, "0.1"),
        row(1, 0, 1, 0.5, 50.0, "0.1"),
    );
    let a = f.results("a.csv", &format!("{RESULTS_HEADER}\n{good}{bad}"));
    let b = f.results("b.csv", &format!("{RESULTS_HEADER}\n{bad}{good}"));
    let oa = f.score(&a, &[]);
    let ja = std::fs::read(&f.json).unwrap();
    let ob = f.score(&b, &[]);
    let jb = std::fs::read(&f.json).unwrap();
    assert_eq!(oa.status.code(), Some(0), "{}", text(&oa));
    assert_eq!(ob.status.code(), Some(0), "{}", text(&ob));
    let strip = |o: &Output| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| !l.starts_with("wrote"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&oa), strip(&ob));
    let (va, vb): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&ja).unwrap(),
        serde_json::from_slice(&jb).unwrap(),
    );
    assert_eq!(va["instances"], vb["instances"]);
    // The exact one (the smaller pose row) took the GT.
    assert_eq!(va["instances"][0]["add"].as_f64(), Some(0.0));
    assert!(
        strip(&oa).contains("1 estimates not used"),
        "{}",
        strip(&oa)
    );
}

#[test]
fn score_refuses_negative_times() {
    let f = fixture();
    let r = f.results(
        "r_time.csv",
        &format!(
            "{RESULTS_HEADER}\n{}{}",
            row(1, 0, 1, 0.9, 0.0, "0.1"),
            row(1, 1, 1, 0.9, 0.0, "-0.5")
        ),
    );
    f.refused(&r, &["r_time.csv", "line 3", "`time`", "negative"]);
}

#[test]
fn score_refuses_empty_files() {
    let f = fixture();
    let r = f.results("r_empty.csv", "");
    f.refused(&r, &["r_empty.csv", "empty file"]);
    let r = f.results("r_header.csv", &format!("{RESULTS_HEADER}\n"));
    f.refused(&r, &["r_header.csv", "no estimates"]);
}

/// Runs `bico validate` expecting errors, each naming its file (and field), and no file changed.
fn validate_refuses(root: &Path, data: &Path, want: &[&[&str]]) {
    let before = snapshot(root);
    let o = bico(&["validate", data.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    for w in want {
        assert!(
            t.lines()
                .any(|l| l.starts_with("error") && w.iter().all(|x| l.contains(x))),
            "no error line with {w:?} in: {t}"
        );
    }
    assert!(snapshot(root) == before, "a file changed: {t}");
}

fn truncate(p: &Path) {
    let b = std::fs::read(p).unwrap();
    std::fs::write(p, &b[..b.len() / 2]).unwrap();
}

#[test]
fn validate_decodes_depth_images() {
    let f = fixture();
    let o = bico(&["validate", f.data.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    truncate(&f.data.join("test/000001/depth/000001.png"));
    validate_refuses(
        &f.root,
        &f.data,
        &[&["test/000001/depth/000001.png", "cannot decode"]],
    );
    // --quick reads the header only.
    let o = bico(&["validate", "--quick", f.data.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

#[test]
fn validate_loads_models() {
    let f = fixture();
    truncate(&f.data.join("models/obj_000001.ply"));
    validate_refuses(&f.root, &f.data, &[&["models/obj_000001.ply"]]);
}

#[test]
fn validate_checks_intrinsics() {
    let f = fixture();
    let p = f.data.join("test/000001/scene_camera.json");
    let mut cam: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    cam["1"]["cam_K"] = serde_json::json!([0, 0, 0, 0, 0, 0, 0, 0, 0]);
    std::fs::write(&p, serde_json::to_string(&cam).unwrap()).unwrap();
    let c = f.data.join("camera.json");
    let mut cj: serde_json::Value = serde_json::from_slice(&std::fs::read(&c).unwrap()).unwrap();
    cj["cx"] = serde_json::json!(-40.0);
    std::fs::write(&c, serde_json::to_string(&cj).unwrap()).unwrap();
    validate_refuses(
        &f.root,
        &f.data,
        &[
            &[
                "scene_camera.json",
                "`1.cam_K`",
                "focal lengths must be positive",
            ],
            &["scene_camera.json", "`1.cam_K`", "cam_K[8] must be 1"],
            &["camera.json", "`cam_K`", "principal point (-40, 5.5)"],
        ],
    );
}

#[test]
fn generate_refuses_impossible_sensor_values_and_touches_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "earlier\n").unwrap();
    let before = snapshot(dir.path());
    for (name, body, key) in [
        (
            "nan.toml",
            "frames = 1\n[[objects]]\nobject = \"can\"\n[[sensor.depth]]\nmodel = \"gaussian\"\nsigma_m = nan\n",
            "sensor.depth[0].sigma_m",
        ),
        (
            "typo.toml",
            "frames = 1\n[[objects]]\nobject = \"can\"\n[[sensor.depth]]\nmodel = \"kinect_v1\"\ntypo_field = 1\n",
            "sensor.depth[0].typo_field",
        ),
    ] {
        let recipe = dir.path().join(name);
        std::fs::write(&recipe, body).unwrap();
        let before = snapshot(dir.path());
        let o = bico(&[
            "generate",
            "--recipe",
            recipe.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "raster",
        ]);
        let t = text(&o);
        assert_ne!(o.status.code(), Some(0), "{t}");
        assert!(t.contains(name) && t.contains(key), "{t}");
        assert!(snapshot(dir.path()) == before, "a file changed: {t}");
    }
    assert_eq!(
        snapshot(&out),
        before
            .into_iter()
            .filter(|(p, _)| p.starts_with(&out))
            .collect()
    );
}
