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
    assert!(e.contains("another run") && e.contains("seed 12"), "{e}");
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

/// Every stored `.bico-tmp-*` file under `root`.
fn temporaries(root: &Path) -> Vec<PathBuf> {
    files(root)
        .into_keys()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".bico-tmp-"))
        })
        .collect()
}

fn refusal(r: &Recipe, o: &JobOptions) -> String {
    match run(r, Path::new("t"), o, &quiet) {
        Err(e @ JobError::Mismatch { .. }) => e.to_string(),
        other => panic!("expected a refusal, got {other:?}"),
    }
}

/// A rerun with another seed, frame count or recipe into a finished or an interrupted dataset
/// is refused, names what differs, and leaves every file byte for byte as it was.
#[test]
fn a_refused_rerun_leaves_every_file_unchanged() {
    let r = recipe(TINY);
    let full = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(full.path(), 1), &quiet).unwrap();
    let part = tempfile::tempdir().unwrap();
    let mut o = opts(part.path(), 1);
    o.stop_after = Some(3);
    run(&r, Path::new("t"), &o, &quiet).unwrap();
    for dir in [full.path(), part.path()] {
        let before = files(dir);
        let mut seed = r.clone();
        seed.seed = 12;
        let e = refusal(&seed, &opts(dir, 1));
        assert!(
            e.contains("shard-0-of-1.json")
                && e.contains("seed 11")
                && e.contains("seed 12")
                && !e.contains("recipe:"),
            "{e}"
        );
        let mut frames = r.clone();
        frames.frames = 6;
        let e = refusal(&frames, &opts(dir, 2));
        assert!(
            e.contains("frames: this folder was generated with 5 frames"),
            "{e}"
        );
        let mut other = r.clone();
        other.compose.instances = [1, 3];
        other.name = "other".into();
        let e = refusal(&other, &opts(dir, 1));
        assert!(
            e.contains("`compose.instances[0]` was 2") && e.contains("`name`"),
            "{e}"
        );
        let after = files(dir);
        assert_eq!(
            before.keys().collect::<Vec<_>>(),
            after.keys().collect::<Vec<_>>()
        );
        for (k, v) in &before {
            assert!(
                v == &after[k],
                "{} was changed by a refused run",
                k.display()
            );
        }
    }
    // A folder holding a dataset that no `bico generate` header accounts for is not written
    // over either.
    let foreign = tempfile::tempdir().unwrap();
    for (p, bytes) in files(full.path()) {
        if !p.starts_with(".bico_job") {
            let dst = foreign.path().join(&p);
            std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
            std::fs::write(dst, bytes).unwrap();
        }
    }
    let before = files(foreign.path());
    let e = refusal(&r, &opts(foreign.path(), 1));
    assert!(
        e.contains("`camera.json`") && e.contains("no resume header"),
        "{e}"
    );
    assert!(
        files(foreign.path()) == before,
        "the foreign dataset changed"
    );
}

/// Resuming with another backend, or after an object's mesh file or texture changed on disk,
/// is refused with what differs; with the files restored the resume is accepted and the result
/// is byte-identical to an uninterrupted run.
#[test]
fn a_resume_with_another_backend_or_a_changed_mesh_is_refused() {
    let models = tempfile::tempdir().unwrap();
    let ply = models.path().join("can.ply");
    let can = crate::library::builtin("soup_can").unwrap().mesh;
    can.write_ply(&ply, 1e-3).unwrap();
    let png = ply.with_extension("png");
    assert!(
        png.is_file(),
        "the PLY writer puts the texture beside the mesh"
    );
    let (ply_bytes, png_bytes) = (std::fs::read(&ply).unwrap(), std::fs::read(&png).unwrap());
    let text = TINY.replace(
        "object = \"soup_can\"",
        &format!("object = {:?}\nscale = 0.001", ply.to_str().unwrap()),
    );
    let mut r = recipe(&text);
    r.frames = 3;
    let whole = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(whole.path(), 1), &quiet).unwrap();
    let d = tempfile::tempdir().unwrap();
    let mut o = opts(d.path(), 1);
    o.stop_after = Some(1);
    assert!(run(&r, Path::new("t"), &o, &quiet).unwrap().interrupted);
    let before = files(d.path());

    // Another backend.
    let raster = JobOptions {
        backend: Backend::Raster,
        ..opts(d.path(), 1)
    };
    let e = refusal(&r, &raster);
    assert!(
        e.contains("backend: this folder was rendered with `cpu")
            && e.contains("this run uses `raster"),
        "{e}"
    );
    // The mesh file changed (the same mesh, a little larger).
    let mut bigger = can.clone();
    for p in &mut bigger.positions {
        *p *= 1.01;
    }
    bigger.write_ply(&ply, 1e-3).unwrap();
    std::fs::write(&png, &png_bytes).unwrap();
    let e = refusal(&r, &opts(d.path(), 1));
    assert!(
        e.contains(&format!("mesh file `{}`", ply.display()))
            && e.contains("the file changed since the folder was generated"),
        "{e}"
    );
    // Only its texture changed.
    std::fs::write(&ply, &ply_bytes).unwrap();
    let mut tex = can.texture.clone().unwrap();
    tex.get_pixel_mut(0, 0).0[0] ^= 0xff;
    tex.save(&png).unwrap();
    let e = refusal(&r, &opts(d.path(), 1));
    assert!(
        e.contains("its texture changed") && !e.contains("the file changed"),
        "{e}"
    );
    assert!(
        files(d.path()) == before,
        "a refused resume changed the folder"
    );
    // Restored: the resume goes on and matches the uninterrupted run.
    std::fs::write(&png, &png_bytes).unwrap();
    let s = run(&r, Path::new("t"), &opts(d.path(), 1), &quiet).unwrap();
    assert_eq!(s.frames_written + s.frames_skipped, 3, "{s:?}");
    assert_same(whole.path(), d.path());
}

/// Killed (simulated) many times, each run commits what it finished, the temporaries a kill
/// left mid-write are removed, and the finished folder is byte-identical to one uninterrupted
/// run.
#[test]
fn repeated_interruptions_make_progress_and_leave_no_debris() {
    let mut r = recipe(TINY);
    r.frames = 20;
    r.frames_per_scene = 10;
    let whole = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(whole.path(), 1), &quiet).unwrap();
    let d = tempfile::tempdir().unwrap();
    let mut skipped = Vec::new();
    for attempt in 0..10 {
        let mut o = opts(d.path(), 1 + attempt % 2);
        o.stop_after = Some(COMMIT_FRAMES + 1);
        let s = run(&r, Path::new("t"), &o, &quiet).unwrap();
        skipped.push(s.frames_skipped);
        // What a kill in the middle of atomic writes leaves behind.
        for (i, sub) in [
            "train_pbr/000000/mask",
            "train_pbr/000001/rgb",
            "train_pbr/000001",
            "models",
            ".bico_job",
            "",
        ]
        .iter()
        .enumerate()
        {
            let dir = d.path().join(sub);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(format!(".bico-tmp-{attempt}x{i}")), b"half").unwrap();
        }
        if !s.interrupted {
            break;
        }
    }
    assert!(skipped.len() >= 3, "{skipped:?}");
    assert!(
        skipped.windows(2).all(|w| w[1] > w[0]),
        "an interrupted run committed nothing: frames already done per run {skipped:?}"
    );
    // The last run found everything done and had planted its own debris after: one more run
    // cleans up and writes nothing.
    let s = run(&r, Path::new("t"), &opts(d.path(), 1), &quiet).unwrap();
    assert_eq!((s.frames_written, s.frames_skipped), (0, 20));
    assert_eq!(temporaries(d.path()), Vec::<PathBuf>::new());
    assert_same(whole.path(), d.path());
}

/// A frame finishing two seconds or more after the last commit is committed at once, even
/// with fewer than [`COMMIT_FRAMES`] pending.
#[test]
fn a_commit_is_at_most_two_seconds_late() {
    let d = tempfile::tempdir().unwrap();
    let ident = identity::Identity {
        format: identity::FORMAT,
        shard: "0/1".into(),
        seed: 0,
        frames: 100,
        backend: "cpu".into(),
        objects: Vec::new(),
        primitives_sha256: String::new(),
        recipe: serde_json::Value::Null,
    };
    let writers = vec![Mutex::new(
        DatasetWriter::create(d.path(), "train_pbr").unwrap(),
    )];
    let mut book = Book {
        manifest: Manifest::open(d.path(), "t", &ident).unwrap(),
        pending: Vec::new(),
        remaining: [(0u32, 100u32)].into_iter().collect(),
        written: 0,
        clamped: 0,
        total: 100,
        fps: 100,
        last_commit: std::time::Instant::now(),
    };
    book.finished(0, 0, 0, &writers).unwrap();
    assert_eq!((book.manifest.len(), book.pending.len()), (0, 1));
    book.last_commit = std::time::Instant::now() - COMMIT_INTERVAL;
    let p = book.finished(1, 0, 0, &writers).unwrap();
    assert_eq!((book.manifest.len(), book.pending.len()), (2, 0));
    assert_eq!(
        p,
        Progress {
            done: 2,
            total: 100
        }
    );
    // The count bound: COMMIT_FRAMES early in a scene, an eighth of the scene later.
    assert_eq!(commit_frames(0), COMMIT_FRAMES);
    assert_eq!(commit_frames(800), 100);
}

/// Shards run into one folder: a shard of another seed is refused (naming the other shard's
/// header) without writing; a shard's own scene folders lose every stale temporary, while in
/// the shared folders only old ones go (a young one may be the other shard's write in flight).
#[test]
fn shards_sharing_a_folder_are_checked_against_each_other() {
    let r = recipe(TINY);
    let one = tempfile::tempdir().unwrap();
    run(&r, Path::new("t"), &opts(one.path(), 1), &quiet).unwrap();
    let d = tempfile::tempdir().unwrap();
    let shard = |i| JobOptions {
        shard: Shard { index: i, count: 2 },
        ..opts(d.path(), 1)
    };
    run(&r, Path::new("t"), &shard(0), &quiet).unwrap();
    let before = files(d.path());
    let mut r2 = r.clone();
    r2.seed = 99;
    let e = refusal(&r2, &shard(1));
    assert!(
        e.contains("shard-0-of-2.json") && e.contains("another shard") && e.contains("seed 99"),
        "{e}"
    );
    assert!(
        files(d.path()) == before,
        "a refused shard changed the folder"
    );
    let plant = |sub: &str, name: &str, age_s: u64| {
        let p = d.path().join(sub).join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let f = std::fs::File::create(&p).unwrap();
        f.set_modified(std::time::SystemTime::now() - std::time::Duration::from_secs(age_s))
            .unwrap();
        p
    };
    let young = plant("", ".bico-tmp-young", 0);
    let old = plant("models", ".bico-tmp-old", 3600);
    let own = plant("train_pbr/000002/mask", ".bico-tmp-own", 0);
    run(&r, Path::new("t"), &shard(1), &quiet).unwrap();
    assert!(young.is_file() && !old.exists() && !own.exists());
    std::fs::remove_file(&young).unwrap();
    let mut want = files(one.path());
    want.retain(|p, _| !p.starts_with(".bico_job"));
    let mut got = files(d.path());
    got.retain(|p, _| !p.starts_with(".bico_job"));
    assert!(
        want == got,
        "two shards in one folder differ from the one-shot run"
    );
}
