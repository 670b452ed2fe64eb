//! Tests of the dataset validation, on a small generated dataset broken on purpose.

use super::*;
use crate::bop::images::RgbFormat;
use crate::bop::scene::GtInfo;
use crate::bop::scene::{CameraJson, GtInstance};
use crate::bop::writer::{DatasetWriter, FrameData};
use crate::bop::{images, results};
use crate::bop::{ModelInfo, ModelsInfo};
use crate::camera::{DepthMap, Intrinsics};
use crate::pose::Pose;
use glam::DVec3;
use image::{GrayImage, RgbImage};

/// Replaces the last occurrence (frame 1 of the generated scene).
fn rreplace(s: &str, from: &str, to: &str) -> String {
    let i = s.rfind(from).unwrap();
    format!("{}{to}{}", &s[..i], &s[i + from.len()..])
}

fn errors(p: &[Problem]) -> Vec<&Problem> {
    p.iter().filter(|p| p.severity == Severity::Error).collect()
}

/// A small valid dataset: 2 frames, obj 1 and 2, depth and masks.
fn make(root: &Path) {
    let k = Intrinsics::new(40.0, 40.0, 7.5, 5.5, 16, 12).unwrap();
    let mut w = DatasetWriter::create(root, "test").unwrap();
    w.write_camera_json(&CameraJson::from_intrinsics(&k, 1.0))
        .unwrap();
    let mut mi = ModelsInfo::new();
    for id in [1, 2] {
        mi.insert(
            id,
            ModelInfo {
                diameter: 100.0,
                min_x: -50.0,
                min_y: -50.0,
                min_z: -50.0,
                size_x: 100.0,
                size_y: 100.0,
                size_z: 100.0,
                symmetries_discrete: None,
                symmetries_continuous: None,
            },
        );
        std::fs::create_dir_all(root.join("models")).unwrap();
        let tetra = crate::mesh::Mesh {
            positions: vec![
                glam::Vec3::ZERO,
                glam::Vec3::X * 50.0,
                glam::Vec3::Y * 50.0,
                glam::Vec3::Z * 50.0,
            ],
            indices: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            ..Default::default()
        };
        tetra
            .write_ply(&root.join(format!("models/obj_{id:06}.ply")), 1.0)
            .unwrap();
    }
    w.write_models_info(&mi).unwrap();
    let rgb = RgbImage::new(16, 12);
    let depth = DepthMap::zeros(16, 12);
    let mut m = GrayImage::new(16, 12);
    m.put_pixel(2, 3, image::Luma([255]));
    for im in [0, 1] {
        let gt = vec![
            GtInstance {
                obj_id: 1,
                pose: Pose::from_translation(DVec3::new(0.0, 0.0, 1.0)),
            },
            GtInstance {
                obj_id: 2,
                pose: Pose::from_translation(DVec3::new(0.1, 0.0, 1.0)),
            },
        ];
        let info = GtInfo {
            bbox_obj: [2, 3, 0, 0],
            bbox_visib: [2, 3, 0, 0],
            px_count_all: 1,
            px_count_valid: 0,
            px_count_visib: 1,
            visib_fract: 1.0,
        };
        w.write_frame(
            0,
            im,
            FrameData {
                camera: k,
                depth_scale: 1.0,
                cam_w2c: None,
                gt,
                gt_info: vec![info; 2],
                rgb: &rgb,
                rgb_format: RgbFormat::Png,
                depth: Some(&depth),
                masks: vec![m.clone(); 2],
                masks_visib: vec![m.clone(); 2],
                bico: None,
            },
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn generated_dataset_is_clean() {
    let d = tempfile::tempdir().unwrap();
    make(d.path());
    let p = validate(d.path());
    assert!(p.is_empty(), "{p:#?}");
}

#[test]
fn every_problem_is_listed() {
    let d = tempfile::tempdir().unwrap();
    make(d.path());
    let sc = d.path().join("test/000000");
    // 1. unknown obj_id and a NaN pose in another frame.
    let gt = std::fs::read_to_string(sc.join("scene_gt.json")).unwrap();
    let gt = rreplace(&gt, "\"obj_id\": 2", "\"obj_id\": 7");
    let gt = gt.replacen("[1.0, 0.0, 0.0, 0.0, 1.0", "[NaN, 0.0, 0.0, 0.0, 1.0", 1);
    std::fs::write(sc.join("scene_gt.json"), gt).unwrap();
    // 2. 8-bit depth.
    images::write_mask(&sc.join("depth/000001.png"), &GrayImage::new(16, 12)).unwrap();
    // 3. wrong-size mask, a mask value 7, an extra mask, a missing mask.
    images::write_mask(&sc.join("mask/000001_000000.png"), &GrayImage::new(5, 5)).unwrap();
    let mut m = GrayImage::new(16, 12);
    m.put_pixel(0, 0, image::Luma([7]));
    images::write_mask(&sc.join("mask_visib/000001_000000.png"), &m).unwrap();
    images::write_mask(&sc.join("mask_visib/000001_000005.png"), &m).unwrap();
    std::fs::remove_file(sc.join("mask_visib/000001_000001.png")).unwrap();
    // 4. missing rgb, bad gt_info.
    std::fs::remove_file(sc.join("rgb/000000.png")).unwrap();
    let info = std::fs::read_to_string(sc.join("scene_gt_info.json")).unwrap();
    let info = rreplace(&info, "\"visib_fract\": 1.0", "\"visib_fract\": 1.5");
    let info = rreplace(&info, "\"px_count_visib\": 1", "\"px_count_visib\": 0");
    std::fs::write(sc.join("scene_gt_info.json"), info).unwrap();
    // 5. a results CSV with inconsistent times.
    let csv = d.path().join("m_x-test.csv");
    std::fs::write(
        &csv,
        format!(
            "{}\n0,1,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1000,0.5\n0,1,2,0.8,1 0 0 0 1 0 0 0 1,0 0 1000,0.6\n",
            results::RESULTS_HEADER
        ),
    )
    .unwrap();
    let p = validate_with(
        d.path(),
        &ValidateOptions {
            decode_masks: true,
            decode_all: true,
            results_csv: Some(csv),
        },
    );
    let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
    let has = |s: &[&str]| text.iter().any(|t| s.iter().all(|x| t.contains(x)));
    assert!(
        has(&["error", "scene_gt.json", "`0[0].cam_R_m2c`", "non-finite"]),
        "{text:#?}"
    );
    assert!(
        has(&["error", "scene_gt.json", "`1[1].obj_id`", "obj_id 7"]),
        "{text:#?}"
    );
    assert!(has(&["error", "depth/000001.png", "16-bit"]), "{text:#?}");
    assert!(
        has(&["error", "mask/000001_000000.png", "5x5", "16x12"]),
        "{text:#?}"
    );
    assert!(has(&[
        "warning",
        "mask_visib/000001_000000.png",
        "other than 0 and 255"
    ]));
    assert!(
        has(&["error", "mask_visib", "extra gt_ids [5]"]),
        "{text:#?}"
    );
    assert!(
        has(&["error", "mask_visib/000001_000001.png", "missing"]),
        "{text:#?}"
    );
    assert!(has(&["error", "rgb/000000.png", "missing"]), "{text:#?}");
    assert!(
        has(&["error", "scene_gt_info.json", "visib_fract", "1.5"]),
        "{text:#?}"
    );
    assert!(has(&[
        "error",
        "scene_gt_info.json",
        "bbox_visib",
        "px_count_visib is 0"
    ]));
    assert!(has(&["error", "m_x-test.csv", "1 ms"]), "{text:#?}");
}

#[test]
fn malformed_json_and_missing_files() {
    let d = tempfile::tempdir().unwrap();
    make(d.path());
    let sc = d.path().join("test/000000");
    std::fs::write(sc.join("scene_camera.json"), "{\"0\": {").unwrap();
    std::fs::remove_file(d.path().join("models/obj_000002.ply")).unwrap();
    let p = validate(d.path());
    let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
    assert!(text
        .iter()
        .any(|t| t.contains("scene_camera.json") && t.contains("malformed")));
    assert!(text
        .iter()
        .any(|t| t.contains("obj_000002.ply") && t.contains("missing")));
    // Frames of scene_gt now lack a camera entry.
    assert!(text
        .iter()
        .any(|t| t.contains("scene_camera.json") && t.contains("not in scene_camera.json")));
    let e = validate(&d.path().join("nothing"));
    assert_eq!(e.len(), 1);
    assert!(e[0].file.ends_with("nothing"));
}

#[test]
fn truncated_files_and_impossible_intrinsics_are_errors() {
    let d = tempfile::tempdir().unwrap();
    make(d.path());
    let sc = d.path().join("test/000000");
    let truncate = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        std::fs::write(p, &b[..b.len() * 2 / 3]).unwrap();
    };
    truncate(&sc.join("depth/000001.png"));
    truncate(&sc.join("rgb/000000.png"));
    truncate(&d.path().join("models/obj_000002.ply"));
    let cam = std::fs::read_to_string(sc.join("scene_camera.json")).unwrap();
    let cam = rreplace(&cam, "40.0", "0.0");
    let cam = cam.replacen("7.5", "700.5", 1);
    std::fs::write(sc.join("scene_camera.json"), cam).unwrap();
    let p = validate(d.path());
    let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
    let has = |s: &[&str]| text.iter().any(|t| s.iter().all(|x| t.contains(x)));
    assert!(has(&["error", "depth/000001.png", "decode"]), "{text:#?}");
    assert!(has(&["error", "rgb/000000.png", "decode"]), "{text:#?}");
    assert!(has(&["error", "models/obj_000002.ply"]), "{text:#?}");
    assert!(
        has(&["error", "scene_camera.json", "`1.cam_K`", "focal lengths"]),
        "{text:#?}"
    );
    assert!(
        has(&["error", "scene_camera.json", "`0.cam_K`", "principal point"]),
        "{text:#?}"
    );
    // --quick reads headers only: the truncated files pass, the intrinsics still do not.
    let q = validate_with(
        d.path(),
        &ValidateOptions {
            decode_masks: false,
            decode_all: false,
            results_csv: None,
        },
    );
    let qt: Vec<String> = q.iter().map(|p| p.to_string()).collect();
    assert!(!qt.iter().any(|t| t.contains("decode")), "{qt:#?}");
    assert!(qt.iter().any(|t| t.contains("focal lengths")), "{qt:#?}");
}

#[test]
fn real_data_has_no_errors() {
    let Some(root) = crate::real_data_dir() else {
        return;
    };
    for name in ["lm", "lmo", "ycbv"] {
        let p = validate(&root.join(name));
        assert!(errors(&p).is_empty(), "{name}: {:#?}", errors(&p));
        if name == "lmo" {
            let w: Vec<_> = p
                .iter()
                .filter(|p| p.message.contains("orthonormal"))
                .collect();
            assert_eq!(w.len(), 1, "{p:#?}");
            assert!(w[0].message.contains("det = 1.01"), "{}", w[0].message);
        }
    }
}
