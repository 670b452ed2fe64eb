//! End-to-end runs on tiny recipes (160×120, CPU renderer, a few frames).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::*;
use crate::recipe::Recipe;

const TINY: &str = r#"
name = "tiny"
frames = 5
seed = 11
frames_per_scene = 2
[camera]
cam_K = [140.0, 0.0, 79.5, 0.0, 140.0, 59.5, 0.0, 0.0, 1.0]
width = 160
height = 120
[[objects]]
object = "soup_can"
[[objects]]
object = "mug"
obj_id = 7
[compose]
instances = [2, 2]
distractors = [0, 1]
[compose.camera]
distance_m = [0.5, 0.7]
elevation_deg = [40.0, 70.0]
azimuth_deg = [0.0, 360.0]
roll_deg = [-5.0, 5.0]
look_at_jitter_m = 0.01
[[sensor.depth]]
model = "gaussian"
"#;

fn recipe(text: &str) -> Recipe {
    Recipe::from_toml_str(text, Path::new("tiny.toml")).unwrap()
}

fn opts(out: &Path, jobs: usize) -> JobOptions {
    JobOptions {
        backend: Backend::Cpu,
        jobs,
        ..JobOptions::new(out)
    }
}

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut m = BTreeMap::new();
    walk(root, root, &mut m);
    m
}

fn assert_same(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    let ka: Vec<_> = fa.keys().collect();
    let kb: Vec<_> = fb.keys().collect();
    assert_eq!(ka, kb, "different file sets");
    for (k, v) in &fa {
        assert!(v == &fb[k], "{} differs", k.display());
    }
}

fn quiet(_: Progress) {}

#[test]
fn tiny_run_is_a_valid_bop_dataset() {
    let d = tempfile::tempdir().unwrap();
    let r = recipe(TINY);
    let s = run(&r, Path::new("tiny.toml"), &opts(d.path(), 1), &quiet).unwrap();
    assert_eq!(s.frames_written, 5);
    assert_eq!(s.scenes, 0..3);
    assert!(s.backend.starts_with("cpu"), "{}", s.backend);
    let problems = bop::validate(d.path());
    assert!(!bop::validate::has_errors(&problems), "{problems:#?}");
    let root = d.path();
    for f in [
        "camera.json",
        "dataset_info.json",
        "models/models_info.json",
        "models/obj_000001.ply",
        "models/obj_000007.ply",
        "train_pbr/000002/rgb/000000.png",
        "train_pbr/000001/depth/000001.png",
        "train_pbr/000000/mask/000000_000001.png",
        "train_pbr/000000/mask_visib/000001_000000.png",
        "train_pbr/000000/scene_gt_info.json",
    ] {
        assert!(root.join(f).is_file(), "{f}");
    }
    let ds = bop::Dataset::open(root).unwrap();
    let sc = ds.split("train_pbr").unwrap().scene(1).unwrap();
    assert_eq!(sc.frame_ids().unwrap(), &[0, 1]);
    let gt = sc.gt(0).unwrap();
    assert_eq!(gt.len(), 2);
    assert!(gt.iter().all(|g| g.obj_id == 1 || g.obj_id == 7), "{gt:?}");
    let info = bop::read_models_info(&root.join("models/models_info.json")).unwrap();
    // The soup can has a continuous symmetry; its diameter is in mm.
    assert!(info[&1].symmetries_continuous.is_some());
    assert!(info[&1].diameter > 50.0 && info[&1].diameter < 300.0);
    let cams =
        bop::scene::read_scene_camera(&root.join("train_pbr/000000/scene_camera.json")).unwrap();
    assert!(cams[&0].cam_w2c.is_some());
    assert_eq!(cams[&0].depth_scale, 0.1);
}

#[test]
fn output_is_identical_for_one_and_two_jobs_and_after_a_resume() {
    let r = recipe(TINY);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(a.path(), 1), &quiet).unwrap();
    run(&r, Path::new("t"), &opts(b.path(), 2), &quiet).unwrap();
    assert_same(a.path(), b.path());
    // Killed after 3 frames (no final flush), then resumed.
    let mut o = opts(c.path(), 2);
    o.stop_after = Some(3);
    let s = run(&r, Path::new("t"), &o, &quiet).unwrap();
    assert!(s.interrupted);
    let s = run(&r, Path::new("t"), &opts(c.path(), 1), &quiet).unwrap();
    assert!(
        s.frames_skipped < 5 && s.frames_written + s.frames_skipped == 5,
        "{s:?}"
    );
    assert_same(a.path(), c.path());
    // A finished run resumed does nothing.
    let s = run(&r, Path::new("t"), &opts(c.path(), 1), &quiet).unwrap();
    assert_eq!((s.frames_skipped, s.frames_written), (5, 0));
    assert_same(a.path(), c.path());
}

/// The CPU rasterizer writes a valid dataset, byte-identical for one and two jobs, whose
/// visible masks agree with the ray caster's almost pixel for pixel.
#[test]
fn raster_backend_writes_a_valid_deterministic_dataset() {
    let r = recipe(TINY);
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let raster = |out: &Path, jobs| JobOptions {
        backend: Backend::Raster,
        ..opts(out, jobs)
    };
    let s = run(&r, Path::new("t"), &raster(a.path(), 1), &quiet).unwrap();
    assert!(s.backend.starts_with("raster"), "{}", s.backend);
    assert_eq!(s.frames_written, 5);
    let problems = bop::validate(a.path());
    assert!(!bop::validate::has_errors(&problems), "{problems:#?}");
    run(&r, Path::new("t"), &raster(b.path(), 2), &quiet).unwrap();
    assert_same(a.path(), b.path());
    run(&r, Path::new("t"), &opts(c.path(), 1), &quiet).unwrap();
    let (fa, fc) = (files(a.path()), files(c.path()));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fc.keys().collect::<Vec<_>>());
    let (mut px, mut differ) = (0usize, 0usize);
    for (k, v) in &fa {
        if !k.to_string_lossy().contains("mask_visib") {
            continue;
        }
        let ma = image::load_from_memory(v).unwrap().to_luma8();
        let mc = image::load_from_memory(&fc[k]).unwrap().to_luma8();
        px += ma.as_raw().iter().filter(|&&m| m > 0).count();
        differ += ma
            .as_raw()
            .iter()
            .zip(mc.as_raw())
            .filter(|(x, y)| x != y)
            .count();
    }
    eprintln!("raster against the ray caster: {differ} of {px} visible mask pixels differ");
    assert!(px > 1000, "only {px} visible mask pixels");
    assert!(
        (differ as f64) <= 0.005 * px as f64,
        "{differ} of {px} visible mask pixels differ from the ray caster's"
    );
}

#[test]
fn shards_are_disjoint_and_merge_into_the_one_shot_run() {
    let r = recipe(TINY);
    let one = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(one.path(), 1), &quiet).unwrap();
    let merged = tempfile::tempdir().unwrap();
    let mut scenes = Vec::new();
    for i in 0..2 {
        let d = tempfile::tempdir().unwrap();
        let mut o = opts(d.path(), 1);
        o.shard = Shard { index: i, count: 2 };
        let s = run(&r, Path::new("t"), &o, &quiet).unwrap();
        scenes.push(s.scenes.clone());
        // Merge by copying.
        for (p, bytes) in files(d.path()) {
            let dst = merged.path().join(&p);
            if p.starts_with(".bico_job") {
                continue;
            }
            std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
            std::fs::write(dst, bytes).unwrap();
        }
    }
    assert_eq!(scenes, vec![0..1, 1..3]);
    let mut want = files(one.path());
    want.retain(|p, _| !p.starts_with(".bico_job"));
    let got = files(merged.path());
    assert_eq!(
        want.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>()
    );
    for (k, v) in &want {
        assert!(v == &got[k], "{} differs", k.display());
    }
}

#[test]
fn noise_sweep_writes_paired_splits_and_sweep_json() {
    let text = TINY.replace(
        "[[sensor.depth]]\nmodel = \"gaussian\"\n",
        "[sensor]\nnoise_levels = [0.0, 3.0]\n[[sensor.depth]]\nmodel = \"gaussian\"\n",
    );
    let mut r = recipe(&text);
    r.frames = 2;
    let d = tempfile::tempdir().unwrap();
    let s = run(&r, Path::new("t"), &opts(d.path(), 2), &quiet).unwrap();
    assert_eq!(s.splits.len(), 2);
    let sweep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("sweep.json")).unwrap()).unwrap();
    assert_eq!(sweep["splits"][1]["split"], "train_pbr_noise1");
    assert_eq!(sweep["splits"][1]["level"], 3.0);
    let ds = bop::Dataset::open(d.path()).unwrap();
    let s0 = ds.split("train_pbr_noise0").unwrap().scene(0).unwrap();
    let s1 = ds.split("train_pbr_noise1").unwrap().scene(0).unwrap();
    assert_eq!(s0.gt(1).unwrap(), s1.gt(1).unwrap());
    assert_eq!(s0.rgb(1).unwrap(), s1.rgb(1).unwrap());
    let (z0, z1) = (s0.depth(1).unwrap().unwrap(), s1.depth(1).unwrap().unwrap());
    assert_eq!(z0.valid_count(), z1.valid_count());
    let diff = z0
        .data
        .iter()
        .zip(&z1.data)
        .filter(|(a, b)| (**a - **b).abs() > 1e-4)
        .count();
    assert!(
        diff > z0.valid_count() / 2,
        "level 3 noise changed only {diff} pixels"
    );
    let problems = bop::validate(d.path());
    assert!(!bop::validate::has_errors(&problems), "{problems:#?}");
}

#[test]
fn exr_depth_and_preview_are_written() {
    let mut r = recipe(TINY);
    r.frames = 2;
    r.images.exr_depth = true;
    r.images.rgb = crate::recipe::RgbFileFormat::Jpg;
    let d = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(d.path(), 1), &quiet).unwrap();
    let sc = d.path().join("train_pbr/000000");
    assert!(sc.join("rgb/000001.jpg").is_file());
    let exr = std::fs::read(sc.join("depth_clean_exr/000001.exr")).unwrap();
    assert_eq!(&exr[..4], &[0x76, 0x2f, 0x31, 0x01], "EXR magic");
    assert!(sc.join("depth_noisy_exr/000000.exr").is_file());
    let p = d.path().join("preview.png");
    let n = preview::write_preview(d.path(), "train_pbr", 4, &p).unwrap();
    assert_eq!(n, 2);
    let img = image::open(&p).unwrap();
    assert!(img.width() > 3 * 200 && img.height() > 2 * 100);
}

#[test]
fn a_folder_of_another_recipe_is_refused_and_io_errors_name_the_path() {
    let r = recipe(TINY);
    let d = tempfile::tempdir().unwrap();
    let mut o = opts(d.path(), 1);
    o.stop_after = Some(1);
    run(&r, Path::new("t"), &o, &quiet).unwrap();
    let mut r2 = r.clone();
    r2.seed = 12;
    let e = run(&r2, Path::new("t"), &opts(d.path(), 1), &quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("another recipe"), "{e}");
    // The output "folder" is a file.
    let f = d.path().join("file");
    std::fs::write(&f, b"x").unwrap();
    let e = run(&r, Path::new("t"), &opts(&f, 1), &quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("file"), "{e}");
}

#[test]
fn shard_parsing_and_partition() {
    let s: Shard = "1/3".parse().unwrap();
    assert_eq!(s, Shard { index: 1, count: 3 });
    assert!("3/3".parse::<Shard>().is_err());
    assert!("x".parse::<Shard>().is_err());
    assert!("0/0".parse::<Shard>().is_err());
    for total in [0u32, 1, 2, 7, 100] {
        for n in 1..5u32 {
            let mut next = 0;
            for i in 0..n {
                let r = Shard { index: i, count: n }.scenes(total);
                assert_eq!(r.start, next);
                next = r.end;
            }
            assert_eq!(next, total);
        }
    }
}

#[test]
fn occlusion_targets_land_in_their_bins_with_equal_counts() {
    let text = TINY.replace(
        "[[sensor.depth]]",
        "[compose.occlusion]\nbins = [[0.3, 0.6], [0.6, 1.0]]\nmax_renders = 10\noccluders = [1, 1]\n[[sensor.depth]]",
    );
    let mut r = recipe(&text);
    r.frames = 4;
    r.frames_per_scene = 4;
    let d = tempfile::tempdir().unwrap();
    let s = run(&r, Path::new("t"), &opts(d.path(), 2), &quiet).unwrap();
    assert_eq!(s.occlusion_frames, 4);
    let ds = bop::Dataset::open(d.path()).unwrap();
    let sc = ds.split("train_pbr").unwrap().scene(0).unwrap();
    let info =
        bop::scene::read_scene_gt_info(&d.path().join("train_pbr/000000/scene_gt_info.json"))
            .unwrap();
    let mut per_bin = [0; 2];
    for im in 0..4u32 {
        let b = sc.bico(im).unwrap().expect("every frame has a target");
        let want = r.occlusion_bin(im as u64).unwrap();
        assert_eq!(b.visib_range, want);
        let v = info[&im][b.target_gt_id as usize].visib_fract;
        assert_eq!(v, b.visib_fract);
        assert!(
            v >= want[0] && (v < want[1] || want[1] >= 1.0),
            "frame {im}: {v} not in {want:?}"
        );
        per_bin[(im % 2) as usize] += 1;
    }
    assert_eq!(per_bin, [2, 2]);
    let problems = bop::validate(d.path());
    assert!(!bop::validate::has_errors(&problems), "{problems:#?}");
}
