//! End-to-end test of `bico study` on a tiny recipe: generate → train → evaluate → score →
//! report, run as the binary does. Checks that the report, plots and results.json exist, every
//! number is finite, the ensemble beats the random-pose baseline on the clean bin, a rerun skips
//! every finished stage with identical numbers, a second independent run gives the same
//! numbers, `--report-only` and `--compare` work, the mask-quality sweep gives the masks the
//! IoU its level says, and bico's ICP estimates exported with `--export-bop` and imported as an
//! external estimator give the figures of the `icp` variant.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bico() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bico"))
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

/// Two objects, 128x96 images, 64 training frames, 2 occlusion bins and two noise sweeps (depth
/// and RGB) of two levels, 4 frames each, a distance sweep (0.5 and 1.5 m), a blob-hole sweep
/// (half the object's depth dropped) and a truncation sweep on 2 frames per level or bin, one
/// mask-quality sweep (half the mask wrong) on 3 frames; eight epochs
/// of the small network at 64 points (about 300 steps: enough to beat the centroid-anchored
/// random rotation on ADD-S).
fn tiny_recipe(dir: &Path) -> PathBuf {
    let s = scenes();
    let text = format!(
        r#"
[study]
name = "tiny"
seed = 5
objects = ["cracker_box", "soup_can"]
image = [128, 96]
bootstrap_samples = 100

[train_data]
recipe = "{}"
frames = 64

[occlusion]
recipe = "{}"
bins = [[0.9, 1.0], [0.5, 0.6]]
frames_per_bin = 4

[noise]
recipe = "{}"
frames = 4

[[noise.sweeps]]
name = "kinect_axial"
model = {{ model = "kinect_v1", lateral_base_px = 0.0, lateral_angle_px = 0.0 }}
levels = [0.0, 3.0]

[[noise.sweeps]]
name = "rgb_blur"
rgb = {{ model = "gaussian_blur" }}
levels = [0.0, 4.0]

[distance]
recipe = "{}"
frames = 2
distances_m = [0.5, 1.5]

[holes]
frames = 2

[[holes.sweeps]]
kind = "blobs"
levels = [0.0, 0.5]

[truncation]
frames_per_bin = 2

[masks]
frames = 3

[[masks.sweeps]]
kind = "wrong"
levels = [0.0, 0.5]

[train]
epochs = 8
points = 64
crop = 32
batch = 4

[evaluate]
variants = ["pose-reg", "full", "ransac", "icp"]
bop19 = true

[real]
datasets = ["ycbv", "lm"]
recipe = "{}"
frames = 2
epochs = 1
"#,
        s.join("tabletop.toml").display(),
        s.join("occlusion-sweep.toml").display(),
        s.join("noise-sweep.toml").display(),
        s.join("distance-sweep.toml").display(),
        s.join("ycbv-like.toml").display()
    );
    let p = dir.join("tiny.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn numbers(v: &serde_json::Value, out: &mut Vec<f64>) {
    match v {
        serde_json::Value::Number(n) => out.push(n.as_f64().unwrap()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| numbers(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| numbers(x, out)),
        _ => {}
    }
}

fn strip_times(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(stages) = v.get_mut("stages").and_then(|s| s.as_array_mut()) {
        for s in stages {
            s["seconds"] = 0.into();
            s["skipped"] = false.into();
        }
    }
    // The training log's step times and throughput are timings too.
    if let Some(t) = v.get_mut("training").filter(|t| t.is_object()) {
        t["step_instances_per_s"] = 0.into();
        if let Some(steps) = t.get_mut("steps").and_then(|s| s.as_array_mut()) {
            for s in steps {
                s["seconds"] = 0.into();
            }
        }
    }
    v
}

fn clean_cell<'a>(r: &'a serde_json::Value, variant: &str) -> &'a serde_json::Value {
    let bin = &r["sweeps"][0]["bins"][0];
    bin["cells"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["variant"] == variant)
        .unwrap_or_else(|| panic!("no {variant} cell in the clean bin"))
}

#[test]
fn tiny_study_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = tiny_recipe(tmp.path());
    let out = tmp.path().join("out");
    let st = bico()
        .args(["study", "--recipe"])
        .arg(&recipe)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success(), "bico study failed");

    let report = out.join("report");
    assert!(report.join("report.md").is_file());
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("## Ablation") && md.contains("full − pose-reg"));
    assert!(md.contains("## Breakdown points") && md.contains("| score |"));
    // Learning is visible: the Training section, its plots, and the logs in results.json.
    assert!(md.contains("## Training") && md.contains("## Per object"));
    for stem in ["training_loss", "training_accuracy", "training_rotation"] {
        assert!(report.join(format!("{stem}.png")).is_file(), "{stem}");
    }
    for sweep in ["occlusion", "noise_kinect_axial"] {
        for stem in [
            "adds_auc",
            "adds_lt_2cm",
            "ad_lt_01d",
            "adds_threshold_curve",
        ] {
            let png = report.join(format!("{sweep}_{stem}.png"));
            let img = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
            assert!(img.width() > 100);
            assert!(report.join(format!("{sweep}_{stem}.svg")).is_file());
        }
    }
    let overlays: Vec<_> = std::fs::read_dir(report.join("overlays"))
        .unwrap()
        .collect();
    assert!(!overlays.is_empty());

    let r = read_json(&out.join("results.json"));
    let training = &r["training"];
    assert!(
        !training["steps"].as_array().unwrap().is_empty()
            && !training["val"].as_array().unwrap().is_empty(),
        "results.json carries the training log"
    );
    let mut all = Vec::new();
    numbers(&r, &mut all);
    assert!(all.len() > 100 && all.iter().all(|x| x.is_finite()));
    let variants: Vec<&str> = r["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(variants[variants.len() - 2..], ["random", "random-scene"]);
    // Every sweep but the sim-to-real one has a breakdown point per variant and metric.
    for sw in r["sweeps"].as_array().unwrap() {
        let n = sw
            .get("breakdown")
            .and_then(|b| b.as_array())
            .map_or(0, |b| b.len());
        let want = if sw["name"] == "real" {
            0
        } else {
            2 * variants.len()
        };
        assert_eq!(n, want, "breakdown points of {}", sw["name"]);
    }

    // Both random baselines are recorded on the clean (unoccluded) bin. The ensemble must beat
    // the uninformed random pose (random rotation at a random depth point of the frame) by a
    // wide margin, and the centroid-anchored random rotation (`random`: it knows where the
    // object is, a strong baseline for ADD-S) by at least 2 points, which needs a trained
    // network (measured in release: full 86.6, random 80.1, pose-reg 85.3; with 2 epochs on 16
    // frames the ensemble lost to it, 78.9 against 80.1).
    let auc = |v: &str| {
        clean_cell(&r, v)["metrics"]["adds_auc"]["value"]
            .as_f64()
            .unwrap()
    };
    let (full, random, scene, pose_reg) = (
        auc("full"),
        auc("random"),
        auc("random-scene"),
        auc("pose-reg"),
    );
    let n = clean_cell(&r, "random-scene")["metrics"]["n"]
        .as_u64()
        .unwrap();
    assert!(n > 0 && random > 0.0);
    eprintln!(
        "clean bin ADD-S AUC: full {full:.1}, pose-reg {pose_reg:.1}, random {random:.1}, \
         random-scene {scene:.1} (n {n})"
    );
    assert!(
        full > scene + 30.0,
        "full {full:.1} vs random-scene {scene:.1}"
    );
    assert!(
        full > random + 2.0,
        "full {full:.1} vs the centroid-anchored random rotation {random:.1}"
    );

    // The [real] sim-to-real section: run on the real frames when BICO_REAL_DATA is given,
    // otherwise skipped and said so in the report.
    let real = r["sweeps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "real");
    match std::env::var_os("BICO_REAL_DATA").filter(|v| !v.is_empty()) {
        Some(_) => {
            let real = real.expect("BICO_REAL_DATA is set but results.json has no real sweep");
            let labels: Vec<&str> = real["bins"]
                .as_array()
                .unwrap()
                .iter()
                .map(|b| b["label"].as_str().unwrap())
                .collect();
            assert_eq!(labels, ["ycbv", "lm"]);
            for b in real["bins"].as_array().unwrap() {
                let n = b["cells"][0]["metrics"]["n"].as_u64().unwrap();
                assert!(n > 0, "no real instance scored in {}", b["label"]);
            }
            assert!(md.contains("## Real frames (sim-to-real)"));
            assert!(out.join("run_real").join("run.json").is_file());
        }
        None => {
            bico_dataset::test_skip::skip(
                bico_dataset::test_skip::Need::RealData,
                "the study's [real] section: set BICO_REAL_DATA to the shared data folder",
            );
            assert!(real.is_none() && md.contains("Not run: the [real] sim-to-real section"));
        }
    }

    // Determinism: a second, independent run gives the same numbers (timings aside).
    let out2 = tmp.path().join("out2");
    let st = bico()
        .args(["study", "--recipe"])
        .arg(&recipe)
        .arg("--out")
        .arg(&out2)
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(
        strip_times(read_json(&out2.join("results.json"))),
        strip_times(r.clone())
    );

    // Rerun: every stage is skipped and the numbers are identical.
    let first = strip_times(r);
    let st = bico()
        .args(["study", "--recipe"])
        .arg(&recipe)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let again = read_json(&out.join("results.json"));
    assert!(again["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["stage"].as_str().unwrap().starts_with("generate") || s["stage"] == "train")
        .all(|s| s["skipped"] == true));
    assert_eq!(strip_times(again), first);

    // --report-only rewrites the report; --compare with itself shows no difference.
    std::fs::remove_file(report.join("report.md")).unwrap();
    assert!(bico()
        .arg("study")
        .arg("--report-only")
        .arg(&out)
        .status()
        .unwrap()
        .success());
    assert!(report.join("report.md").is_file());
    let cmp = tmp.path().join("cmp");
    let o = bico()
        .args(["study", "--compare"])
        .arg(&out)
        .arg(&out)
        .arg("--out")
        .arg(&cmp)
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("The recipes are identical"));
    assert!(cmp.join("compare.md").is_file() && cmp.join("compare.json").is_file());

    mask_sweep_checks(&out, &first);
    new_sweep_checks(&out, &first);
    bop19_checks(&out, &first);
    pretrained_round_trip(tmp.path(), &recipe, &out, &first);
    external_round_trip(tmp.path(), &recipe, &out);
}

/// `[train] pretrained` studies a network trained elsewhere: pointed at the first study's run,
/// a study of the same recipe (without its [real] section) generates no training set, runs no
/// train stage, and gives the same figures in every synthetic sweep. A run of other objects is
/// refused before anything is written.
fn pretrained_round_trip(tmp: &Path, recipe: &Path, out: &Path, first: &serde_json::Value) {
    let base = std::fs::read_to_string(recipe).unwrap();
    let synthetic = &base[..base.find("\n[real]").unwrap()];
    let with_run = |run: &Path| {
        let p = tmp.join("pretrained.toml");
        let text = synthetic.replace(
            "[train]\n",
            &format!("[train]\npretrained = {:?}\n", run.to_string_lossy()),
        );
        assert_ne!(text, synthetic);
        std::fs::write(&p, text).unwrap();
        p
    };
    let out3 = tmp.join("out_pretrained");
    let o = bico()
        .args(["study", "--recipe"])
        .arg(with_run(&out.join("run")))
        .arg("--out")
        .arg(&out3)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out3.join("data/train").exists() && !out3.join("run").exists());
    let r = read_json(&out3.join("results.json"));
    assert!(r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["stage"] != "train" && s["stage"] != "generate_train"));
    let synthetic_sweeps = |v: &serde_json::Value| -> Vec<serde_json::Value> {
        v["sweeps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["name"] != "real")
            .cloned()
            .collect()
    };
    assert_eq!(synthetic_sweeps(&r), synthetic_sweeps(first));
    assert_eq!(strip_times(r.clone())["training"], first["training"]);

    // A run that lacks one of the study's objects.
    let other = tmp.join("other_run");
    std::fs::create_dir_all(&other).unwrap();
    let mut manifest = read_json(&out.join("run/run.json"));
    // Two classes as the network has, but object 7 instead of the study's object 2.
    manifest["objects"] = serde_json::json!([1, 7]);
    std::fs::write(other.join("run.json"), manifest.to_string()).unwrap();
    std::fs::copy(out.join("run/best.ckpt"), other.join("best.ckpt")).unwrap();
    let out4 = tmp.join("out_other");
    let o = bico()
        .args(["study", "--recipe"])
        .arg(with_run(&other))
        .arg("--out")
        .arg(&out4)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("train.pretrained") && err.contains("missing [2]"),
        "{err}"
    );
    assert!(!out4.exists(), "a refused study wrote {}", out4.display());
}

fn png_mask(p: &Path) -> Vec<bool> {
    let img = image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_luma8();
    img.as_raw().iter().map(|&v| v != 0).collect()
}

/// The mask-quality sweep: the estimator's copy has the scenes' true ground truth (the same
/// scene_gt.json and scene_gt_info.json) and perturbed masks whose IoU with the true ones is the
/// level's (1 - f) / (1 + f), as recorded in results.json and the report.
fn mask_sweep_checks(out: &Path, r: &serde_json::Value) {
    let sw = r["sweeps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "mask_wrong")
        .expect("a mask_wrong sweep");
    let ious: Vec<f64> = sw["bins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["mask_iou"].as_f64().expect("mask_iou of every bin"))
        .collect();
    assert_eq!(ious[0], 1.0);
    // (1 - f) / (1 + f) = 1/3 at f = 0.5, up to each small mask's rounding of f |M| pixels
    // (checked exactly per mask below).
    assert!(
        (ious[1] - 1.0 / 3.0).abs() < 0.05,
        "IoU at 50 % wrong: {}",
        ious[1]
    );
    assert_eq!(sw["bins"][1]["label"], "50 % wrong");
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("mean IoU of the given mask with the true one"));

    let (src, given) = (
        out.join("data/masks/test/000000"),
        out.join("data/mask_wrong/test_mask1/000000"),
    );
    for f in ["scene_gt.json", "scene_gt_info.json", "scene_camera.json"] {
        assert_eq!(
            std::fs::read(src.join(f)).unwrap(),
            std::fs::read(given.join(f)).unwrap(),
            "{f}"
        );
    }
    let mut checked = 0;
    for e in std::fs::read_dir(src.join("mask_visib")).unwrap() {
        let name = e.unwrap().file_name();
        let truth = png_mask(&src.join("mask_visib").join(&name));
        let g = png_mask(&given.join("mask_visib").join(&name));
        let total = truth.iter().filter(|&&b| b).count();
        if total == 0 {
            continue;
        }
        // n = round(f |M|) pixels dropped and as many added: IoU (|M| - n) / (|M| + n).
        let n = (0.5 * total as f64).round() as usize;
        let inter = truth.iter().zip(&g).filter(|(a, b)| **a && **b).count();
        let union = truth.iter().zip(&g).filter(|(a, b)| **a || **b).count();
        assert_eq!((inter, union), (total - n, total + n), "{name:?}");
        assert_eq!(g.iter().filter(|&&b| b).count(), total, "{name:?}");
        // Level 0 is the true mask itself.
        let g0 = png_mask(
            &out.join("data/mask_wrong/test_mask0/000000/mask_visib")
                .join(&name),
        );
        assert_eq!(g0, truth);
        checked += 1;
    }
    assert!(checked > 0);
}

/// `[evaluate] bop19`: every bin's cells carry the BOP19 average recalls, in [0, 1], AR the
/// mean of the three; on the clean bin ICP from the centroid beats the uninformed random pose;
/// the report has the table.
fn bop19_checks(out: &Path, r: &serde_json::Value) {
    let occ = &r["sweeps"][0];
    assert_eq!(occ["name"], "occlusion");
    let clean = &occ["bins"][0];
    let fig = |v: &str| {
        clean["cells"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["variant"] == v)
            .unwrap_or_else(|| panic!("{v}"))["bop19"]
            .clone()
    };
    for v in ["pose-reg", "full", "icp", "random", "random-scene"] {
        let f = fig(v);
        let (vsd, mssd, mspd) = (
            f["ar_vsd"].as_f64().unwrap(),
            f["ar_mssd"].as_f64().unwrap(),
            f["ar_mspd"].as_f64().unwrap(),
        );
        for x in [vsd, mssd, mspd] {
            assert!((0.0..=1.0).contains(&x), "{v}: {f}");
        }
        let ar = f["ar"].as_f64().unwrap();
        assert!((ar - (vsd + mssd + mspd) / 3.0).abs() < 1e-12, "{v}: {f}");
        assert!(f["targets"].as_u64().unwrap() > 0);
    }
    assert!(
        fig("icp")["ar_mssd"].as_f64().unwrap() > fig("random-scene")["ar_mssd"].as_f64().unwrap(),
        "ICP {} vs random-scene {}",
        fig("icp"),
        fig("random-scene")
    );
    // Every bin of every synthetic sweep has them.
    for sw in r["sweeps"].as_array().unwrap() {
        for b in sw["bins"].as_array().unwrap() {
            for c in b["cells"].as_array().unwrap() {
                assert!(c.get("bop19").is_some(), "{} {}", sw["name"], b["label"]);
            }
        }
    }
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("### BOP19 average recall"));
}

/// The distance, hole, truncation and RGB sweeps change what they say they change, and each is a
/// sweep of results.json with a bin per level.
fn new_sweep_checks(out: &Path, r: &serde_json::Value) {
    use bico_dataset::bop::Dataset;
    let sweep = |name: &str| {
        r["sweeps"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap_or_else(|| panic!("a {name} sweep"))
            .clone()
    };
    for (name, bins) in [
        ("distance", 2),
        ("holes_blobs", 2),
        ("truncation", 2),
        ("noise_rgb_blur", 2),
    ] {
        assert_eq!(
            sweep(name)["bins"].as_array().unwrap().len(),
            bins,
            "{name}"
        );
    }

    // Distance: the objects' mean depth follows the camera distance, and the Kinect noise on
    // their surface grows with it.
    let mut sigma = Vec::new();
    for (k, d) in [0.5, 1.5].into_iter().enumerate() {
        let dir = out.join(format!("data/distance{k}"));
        let ds = Dataset::open(&dir).unwrap();
        let mut z = Vec::new();
        for sc in ds.split("test_noise1").unwrap().scenes() {
            for &im in sc.frame_ids().unwrap() {
                z.extend(sc.gt(im).unwrap().iter().map(|g| g.pose.t.z));
            }
        }
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        assert!(
            (mean - d).abs() < 0.1 + 0.1 * d,
            "distance {d} m: mean object depth {mean}"
        );
        let q = read_json(&dir.join("noise_quality.json"));
        let l = &q["levels"][1];
        assert_eq!(l["split"], "test_noise1");
        sigma.push(l["depth_sigma_mm"].as_f64().unwrap());
    }
    assert!(
        sigma[0] > 0.0 && sigma[1] > sigma[0],
        "depth sigma {sigma:?}"
    );

    // RGB blur: the colour changes, the depth does not.
    let q = read_json(&out.join("data/noise_rgb_blur/noise_quality.json"));
    assert!(q["levels"][1]["rgb_rms"].as_f64().unwrap() > 1.0);
    assert_eq!(q["levels"][1]["depth_rms_mm"].as_f64(), Some(0.0));

    // Holes: half of every object's valid visible depth pixels dropped (to the rounding of one
    // pixel), nothing else changed.
    let src = Dataset::open(&out.join("data/holes")).unwrap();
    let dst = Dataset::open(&out.join("data/holes_blobs")).unwrap();
    let mut checked = 0;
    for sc in src.split("test").unwrap().scenes() {
        let hs = dst.split("test_holes1").unwrap().scene(sc.id()).unwrap();
        for &im in sc.frame_ids().unwrap() {
            let (d0, d1) = (
                sc.depth(im).unwrap().unwrap(),
                hs.depth(im).unwrap().unwrap(),
            );
            let mut on_object = vec![false; d0.data.len()];
            for gt in 0..sc.gt(im).unwrap().len() as u32 {
                let m = sc.mask_visib(im, gt).unwrap().unwrap();
                let (mut valid, mut dropped) = (0usize, 0usize);
                for (i, &v) in m.as_raw().iter().enumerate() {
                    if v != 0 && d0.data[i] > 0.0 {
                        on_object[i] = true;
                        valid += 1;
                        dropped += (d1.data[i] == 0.0) as usize;
                    }
                }
                if valid >= 25 {
                    let f = dropped as f64 / valid as f64;
                    assert!((f - 0.5).abs() <= 0.02, "frame {im} gt {gt}: dropped {f}");
                    checked += 1;
                }
            }
            for (i, (&a, &b)) in d0.data.iter().zip(&d1.data).enumerate() {
                if !on_object[i] {
                    assert_eq!(a, b, "frame {im}: pixel {i} off the objects changed");
                }
            }
        }
    }
    assert!(checked > 0);

    // Truncation: one object and nothing else per frame, so the visible pixels lost are exactly
    // those the shift moved out of the image; the principal point moved with the content.
    let rec = read_json(&out.join("data/truncation/truncation.json"));
    let frames = rec["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 4);
    let src = Dataset::open(&out.join("data/truncation_source")).unwrap();
    let dst = Dataset::open(&out.join("data/truncation")).unwrap();
    let mut in_bin = 0;
    for f in frames {
        let (sid, im) = (
            f["scene_id"].as_u64().unwrap() as u32,
            f["im_id"].as_u64().unwrap() as u32,
        );
        let shift = [
            f["shift_px"][0].as_i64().unwrap(),
            f["shift_px"][1].as_i64().unwrap(),
        ];
        let s0 = src.split("test").unwrap().scene(sid).unwrap();
        let s1 = dst.split("test").unwrap().scene(sid).unwrap();
        assert_eq!(s0.gt(im).unwrap().len(), 1, "one object, no occluder");
        let m0 = s0.mask_visib(im, 0).unwrap().unwrap();
        let (w, h) = (m0.width() as i64, m0.height() as i64);
        let kept = m0
            .enumerate_pixels()
            .filter(|p| {
                let (x, y) = (p.0 as i64 + shift[0], p.1 as i64 + shift[1]);
                p.2 .0[0] != 0 && (0..w).contains(&x) && (0..h).contains(&y)
            })
            .count() as u64;
        let info = s1.gt_info(im).unwrap().unwrap()[0];
        assert_eq!(info.px_count_visib, kept);
        let v = info.px_count_visib as f64 / info.px_count_all as f64;
        assert!((info.visib_fract - v).abs() < 1e-12);
        let (k0, k1) = (
            s0.scene_camera(im).unwrap().cam_k,
            s1.scene_camera(im).unwrap().cam_k,
        );
        assert_eq!(k1[2], k0[2] + shift[0] as f64);
        assert_eq!(k1[5], k0[5] + shift[1] as f64);
        let bin = [f["bin"][0].as_f64().unwrap(), f["bin"][1].as_f64().unwrap()];
        in_bin += (info.visib_fract >= bin[0] && info.visib_fract <= bin[1]) as usize;
    }
    assert!(in_bin >= 3, "{in_bin} of 4 truncated targets in their bin");
}

/// A sweep's cells of `variant`, bin by bin, then pooled, without the variant's name.
fn variant_figures(r: &serde_json::Value, variant: &str) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for sw in r["sweeps"].as_array().unwrap() {
        let cells = sw["bins"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|b| b["cells"].as_array().unwrap())
            .chain(sw["pooled"].as_array().unwrap())
            .chain(sw["breakdown"].as_array().into_iter().flatten());
        for c in cells.filter(|c| c["variant"] == variant) {
            let mut c = c.clone();
            c["variant"] = "".into();
            // Overlay pictures are drawn for the overlay variant alone.
            c.as_object_mut().unwrap().remove("overlays");
            out.push(c);
        }
    }
    out
}

/// `--export-bop` writes every study split as a BOP dataset with bico's own estimates; those of
/// `icp`, imported as the external estimator `icp-ext`, score exactly as the `icp` variant (every
/// cell, pooled cell and breakdown point), with only the score and report stages rerun. A CSV
/// row naming a scene the study does not have, and a file for a split it does not have, are
/// errors naming the file.
fn external_round_trip(tmp: &Path, recipe: &Path, out: &Path) {
    let export = tmp.join("export");
    let o = bico()
        .args(["study", "--recipe"])
        .arg(recipe)
        .arg("--out")
        .arg(out)
        .arg("--export-bop")
        .arg(&export)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let readme = std::fs::read_to_string(export.join("README.md")).unwrap();
    for id in [
        "occlusion-test",
        "noise_kinect_axial-test_noise1",
        "mask_wrong-test_mask1",
    ] {
        assert!(readme.contains(id), "{id} in the export's README");
        let d = export.join(id);
        assert!(d.join("README.md").is_file() && d.join("test_targets_bop19.json").is_file());
        assert!(d.join("test/000000/scene_gt.json").is_file() && d.join("camera.json").is_file());
        let template = std::fs::read_to_string(d.join("results_template.csv")).unwrap();
        assert!(template.starts_with("scene_id,im_id,obj_id,score,R,t,time\n"));
        assert!(template.lines().count() > 1);
        assert!(d.join("bico/icp.csv").is_file());
    }
    // The exported mask split carries the perturbed masks the estimators are given.
    let given = out.join("data/mask_wrong/test_mask1/000000/mask_visib");
    let name = std::fs::read_dir(&given)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .file_name();
    assert_eq!(
        std::fs::read(
            export
                .join("mask_wrong-test_mask1/test/000000/mask_visib")
                .join(&name)
        )
        .unwrap(),
        std::fs::read(given.join(&name)).unwrap()
    );

    let base = std::fs::read_to_string(recipe).unwrap();
    let with_external = |path: &str| {
        let p = tmp.join("with_external.toml");
        std::fs::write(
            &p,
            format!("{base}\n[[evaluate.external]]\nname = \"icp-ext\"\npath = \"{path}\"\n"),
        )
        .unwrap();
        p
    };
    let study = |p: &Path| {
        bico()
            .args(["study", "--recipe"])
            .arg(p)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };

    // A row naming a scene the study does not have.
    let bad = tmp.join("bad");
    for id in std::fs::read_dir(&export).unwrap() {
        let id = id.unwrap().file_name().to_string_lossy().into_owned();
        let f = export.join(&id).join("bico/icp.csv");
        if f.is_file() {
            std::fs::create_dir_all(bad.join(&id)).unwrap();
            let mut text = std::fs::read_to_string(&f).unwrap();
            if id == "occlusion-test" {
                text.push_str("77,0,1,1,1 0 0 0 1 0 0 0 1,0 0 500,-1\n");
            }
            std::fs::write(bad.join(&id).join("icp.csv"), text).unwrap();
        }
    }
    let o = study(&with_external("bad/{split}/icp.csv"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("bad/occlusion-test/icp.csv")
            && err.contains("line")
            && err.contains("scene_id 77"),
        "{err}"
    );
    // A file for a split the study does not have.
    std::fs::remove_file(bad.join("occlusion-test/icp.csv")).unwrap();
    std::fs::create_dir_all(bad.join("occlusoin-test")).unwrap();
    std::fs::copy(
        export.join("occlusion-test/bico/icp.csv"),
        bad.join("occlusoin-test/icp.csv"),
    )
    .unwrap();
    let o = study(&with_external("bad/{split}/icp.csv"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("occlusoin-test") && err.contains("does not have"),
        "{err}"
    );

    // The round trip.
    let o = study(&with_external("export/{split}/bico/icp.csv"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read_json(&out.join("results.json"));
    assert!(r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["stage"] != "score" && s["stage"] != "report")
        .all(|s| s["skipped"] == true));
    let variants: Vec<&str> = r["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(variants.contains(&"icp-ext"));
    let (icp, ext) = (variant_figures(&r, "icp"), variant_figures(&r, "icp-ext"));
    assert!(icp.len() > 10);
    assert_eq!(ext, icp);
    // Its paired test against icp finds no difference.
    let pair = r["paired"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["a"] == "icp-ext" && p["b"] == "icp")
        .expect("a paired test of icp-ext against icp");
    assert_eq!(pair["diff"].as_f64(), Some(0.0), "{pair}");
    assert_eq!(pair["significant"], false);
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("External estimators") && md.contains("icp-ext"));
}
