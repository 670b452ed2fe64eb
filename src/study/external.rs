//! Bring your own estimator: the study's test splits exported as BOP datasets for a method that
//! runs outside bico, and that method's BOP19 results CSVs read back as one more variant of the
//! study (`[[evaluate.external]]`), scored, tabulated, plotted and tested like bico's own.
//!
//! A study split is named by its id `<dataset>-<split>`, the dataset folder under `OUT/data/`
//! and the split in it: `occlusion-test`, `noise_kinect_axial-test_noise2`,
//! `mask_erode-test_mask1`, and for the `[real]` section the real dataset's folder name and
//! split (`ycbv-test`). An external estimator's `path` holds `{split}` once, replaced by each id.
//!
//! This module reads and checks CSVs and copies datasets; it never scores (that is
//! `super::score`).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use bico_dataset::bop::{self, Dataset, Estimate};

use super::generate::{TestBin, REAL_SWEEP};
use super::recipe::{ExternalEstimator, StudyRecipe};

/// The placeholder of a path pattern.
pub const SPLIT_PLACEHOLDER: &str = "{split}";

/// The id of split `split` of dataset folder `dir`: `<folder name>-<split>`.
pub fn split_id(dir: &Path, split: &str) -> String {
    let name = dir
        .file_name()
        .map_or("data".into(), |n| n.to_string_lossy().into_owned());
    format!("{name}-{split}")
}

/// The external estimators of `s` with their path patterns made absolute: a relative pattern
/// is relative to the folder of the study recipe `recipe_file`.
pub fn resolve_paths(s: &mut StudyRecipe, recipe_file: &Path) {
    let base = recipe_file.parent().unwrap_or(Path::new("."));
    if let Some(p) = &mut s.train.pretrained {
        if Path::new(p.as_str()).is_relative() {
            *p = base.join(&*p).to_string_lossy().into_owned();
        }
    }
    for e in &mut s.evaluate.external {
        if Path::new(&e.path).is_relative() {
            e.path = base.join(&e.path).to_string_lossy().into_owned();
        }
    }
}

/// The results file of `e` for the split id `id`.
pub fn results_file(e: &ExternalEstimator, id: &str) -> PathBuf {
    PathBuf::from(e.path.replacen(SPLIT_PLACEHOLDER, id, 1))
}

/// Refuses files that match `e`'s pattern for a split the study does not have (a typo in a
/// split id would otherwise go unnoticed): the folder of the path component holding `{split}`
/// is listed, and every entry that fits the component's text around `{split}` and makes the
/// whole pattern an existing file must name one of `known`.
pub fn check_unknown_splits(e: &ExternalEstimator, known: &BTreeSet<String>) -> anyhow::Result<()> {
    let pattern = Path::new(&e.path);
    let comps: Vec<String> = pattern
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let Some(k) = comps.iter().position(|c| c.contains(SPLIT_PLACEHOLDER)) else {
        bail!(
            "evaluate.external {:?}: path {:?} has no {{split}}",
            e.name,
            e.path
        );
    };
    let parent: PathBuf = comps[..k].iter().collect();
    let parent = if parent.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        parent
    };
    let (pre, post) = comps[k]
        .split_once(SPLIT_PLACEHOLDER)
        .expect("the component holds the placeholder");
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return Ok(()); // A missing folder is reported by the first missing file.
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(id) = name
            .strip_prefix(pre)
            .and_then(|r| r.strip_suffix(post))
            .filter(|id| !id.is_empty())
        else {
            continue;
        };
        let file = results_file(e, id);
        if !known.contains(id) && file.is_file() {
            bail!(
                "evaluate.external {:?}: {} names split {id:?}, which this study does not have \
                 (its splits: {})",
                e.name,
                file.display(),
                known.iter().cloned().collect::<Vec<_>>().join(", ")
            );
        }
    }
    Ok(())
}

/// Reads the results file of external estimator `name` for split `split` of `ds` and checks
/// every row against the study's data: its scene must be a scene of the split, its image a
/// frame of that scene, its object one of the dataset's models. The error names the file, the
/// line and what is wrong. An estimate of a study object that is not in that image is kept (it
/// matches no ground truth, as in BOP scoring).
pub fn read_external(
    file: &Path,
    ds: &Dataset,
    split: &str,
    name: &str,
) -> anyhow::Result<Vec<Estimate>> {
    if !file.is_file() {
        bail!(
            "evaluate.external {name:?}: no results file {} for split {split} of {} \
             (every split of the study needs one; `bico study --export-bop DIR` lists them)",
            file.display(),
            ds.root().display()
        );
    }
    let rows = bop::read_results_lines(file)
        .with_context(|| format!("evaluate.external {name:?}: reading {}", file.display()))?;
    let sp = ds
        .split(split)
        .with_context(|| format!("{} has no split {split}", ds.root().display()))?;
    let mut frames: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
    for scene in sp.scenes() {
        frames.insert(scene.id(), scene.frame_ids()?.iter().copied().collect());
    }
    let objects: BTreeSet<u32> = ds
        .models_info()
        .map(|m| m.keys().copied().collect())
        .unwrap_or_default();
    let list = |v: &mut dyn Iterator<Item = u32>| {
        let v: Vec<String> = v.map(|x| x.to_string()).collect();
        if v.len() > 12 {
            format!("{}, ... ({} in all)", v[..12].join(", "), v.len())
        } else {
            v.join(", ")
        }
    };
    let mut out = Vec::with_capacity(rows.len());
    for (line, e) in rows {
        let at = format!("{} line {line}", file.display());
        let Some(ims) = frames.get(&e.scene_id) else {
            bail!(
                "{at}: scene_id {} is not a scene of study split {} (its scenes: {})",
                e.scene_id,
                split_id(ds.root(), split),
                list(&mut frames.keys().copied())
            );
        };
        if !ims.contains(&e.im_id) {
            bail!(
                "{at}: im_id {} is not an image of scene {} of study split {} (its images: {})",
                e.im_id,
                e.scene_id,
                split_id(ds.root(), split),
                list(&mut ims.iter().copied())
            );
        }
        if !objects.is_empty() && !objects.contains(&e.obj_id) {
            bail!(
                "{at}: obj_id {} is not an object of the study (its objects: {})",
                e.obj_id,
                list(&mut objects.iter().copied())
            );
        }
        out.push(e);
    }
    Ok(out)
}

/// The study splits of `bins`, once each, in order: `(dataset folder, split, id, sweep)`.
pub fn study_splits(bins: &[TestBin]) -> Vec<(PathBuf, String, String, String)> {
    let mut out: Vec<(PathBuf, String, String, String)> = Vec::new();
    for b in bins {
        if !out.iter().any(|(d, s, ..)| *d == b.dir && *s == b.split) {
            out.push((
                b.dir.clone(),
                b.split.clone(),
                split_id(&b.dir, &b.split),
                b.sweep.clone(),
            ));
        }
    }
    out
}

/// Hard-links (or copies) every file under `src` into `dst`.
fn link_tree(src: &Path, dst: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dst).with_context(|| format!("creating {}", dst.display()))?;
    for entry in std::fs::read_dir(src).with_context(|| format!("reading {}", src.display()))? {
        let entry = entry.with_context(|| format!("reading {}", src.display()))?;
        let (from, to) = (entry.path(), dst.join(entry.file_name()));
        if from.is_dir() {
            link_tree(&from, &to)?;
        } else if std::fs::hard_link(&from, &to).is_err() {
            std::fs::copy(&from, &to)
                .with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
        }
    }
    Ok(())
}

/// What the README of one exported split says about its sweep.
fn sweep_note(sweep: &str, bins: &[&TestBin]) -> String {
    let labels: Vec<&str> = bins.iter().map(|b| b.label.as_str()).collect();
    if sweep == "occlusion" {
        format!(
            "The occlusion sweep: every frame has one target instance in a visible-fraction bin; \
             the study scores every instance, and groups them into the bins {} by the \
             `visib_fract` of `scene_gt_info.json`.",
            labels.join(", ")
        )
    } else if sweep == REAL_SWEEP {
        "A real BOP dataset of the `[real]` sim-to-real section; it is not copied here (see \
         below)."
            .into()
    } else if let Some(name) = sweep.strip_prefix("mask_") {
        format!(
            "Mask-quality sweep `{name}`, {}: `mask_visib/` holds the perturbed masks the \
             estimator is given (what a segmenter would produce); use them as your method's \
             segmentation. The study scores against the true poses (`scene_gt.json`).",
            labels.join(", ")
        )
    } else {
        format!(
            "Depth-noise sweep `{}`, {}: the same scenes as the sweep's other levels.",
            sweep.trim_start_matches("noise_"),
            labels.join(", ")
        )
    }
}

/// `bico study --export-bop DIR`: every test split of the study (`bins`, generated into the
/// study's data folder) as a BOP dataset `DIR/<split id>/` holding the split as `test/` (hard
/// links where possible), `camera.json`, `models/`, `test_targets_bop19.json`, a results-CSV
/// template `results_template.csv` (one row per target, identity pose) and a README; where the
/// study has evaluated it, bico's own estimates as `bico/<variant>.csv`. A real dataset of the
/// `[real]` section is not copied: its folder gets the README (naming the dataset), the targets,
/// the template and bico's estimates. `estimates(dir, split)` is the folder of bico's CSVs.
/// `DIR/README.md` lists the splits and the recipe lines that import results.
pub fn export_bop(
    s: &StudyRecipe,
    bins: &[TestBin],
    estimates: &dyn Fn(&Path, &str) -> PathBuf,
    out: &Path,
) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut ids = Vec::new();
    for (dir, split, id, sweep) in study_splits(bins) {
        let dst = out.join(&id);
        if dst.exists() {
            std::fs::remove_dir_all(&dst).with_context(|| format!("removing {}", dst.display()))?;
        }
        std::fs::create_dir_all(&dst).with_context(|| format!("creating {}", dst.display()))?;
        let ds = Dataset::open(&dir).with_context(|| format!("opening {}", dir.display()))?;
        let sp = ds
            .split(&split)
            .with_context(|| format!("{} has no split {split}", dir.display()))?;
        let real = sweep == REAL_SWEEP;
        if !real {
            let f = dir.join("camera.json");
            if f.is_file() {
                std::fs::copy(&f, dst.join("camera.json"))
                    .with_context(|| format!("copying {}", f.display()))?;
            }
            link_tree(&dir.join("models"), &dst.join("models"))?;
            link_tree(sp.path(), &dst.join("test"))?;
        }
        // Targets: every annotated instance, by image and object (the study scores those with
        // a visible fraction of at least 0.1, or in the bin's range on the occlusion split).
        let mut targets = String::from("[\n");
        let mut template = format!("{}\n", bop::results::RESULTS_HEADER);
        let mut n_targets = 0usize;
        for scene in sp.scenes() {
            for &im in scene.frame_ids()? {
                let mut count: BTreeMap<u32, usize> = BTreeMap::new();
                for g in scene.gt(im)? {
                    *count.entry(g.obj_id).or_default() += 1;
                }
                for (obj, n) in count {
                    if n_targets > 0 {
                        targets.push_str(",\n");
                    }
                    let _ = write!(
                        targets,
                        "  {{\"im_id\": {im}, \"inst_count\": {n}, \"obj_id\": {obj}, \"scene_id\": {}}}",
                        scene.id()
                    );
                    for _ in 0..n {
                        let _ = writeln!(
                            template,
                            "{},{im},{obj},1,1 0 0 0 1 0 0 0 1,0 0 0,-1",
                            scene.id()
                        );
                    }
                    n_targets += 1;
                }
            }
        }
        targets.push_str("\n]\n");
        std::fs::write(dst.join("test_targets_bop19.json"), targets)
            .with_context(|| format!("writing {}", dst.display()))?;
        std::fs::write(dst.join("results_template.csv"), template)
            .with_context(|| format!("writing {}", dst.display()))?;
        // bico's own estimates, where evaluated.
        let est_dir = estimates(&dir, &split);
        let mut own = Vec::new();
        for v in &s.evaluate.variants {
            let f = est_dir.join(format!("{v}.csv"));
            if f.is_file() {
                std::fs::create_dir_all(dst.join("bico"))?;
                std::fs::copy(&f, dst.join("bico").join(format!("{v}.csv")))
                    .with_context(|| format!("copying {}", f.display()))?;
                own.push(v.clone());
            }
        }
        let sweep_bins: Vec<&TestBin> = bins
            .iter()
            .filter(|b| b.dir == dir && b.split == split)
            .collect();
        let mut readme = format!(
            "# Study split `{id}`\n\n{}\n\n",
            sweep_note(&sweep, &sweep_bins)
        );
        if real {
            let _ = writeln!(
                readme,
                "The data: split `{split}` of the BOP dataset {} (not copied).\n",
                dir.display()
            );
        } else {
            readme.push_str(
                "A BOP dataset (https://bop.felk.cvut.cz/datasets/ layout):\n\n\
                 - `camera.json`: the camera (`cam_K` of every frame is in `test/<scene>/scene_camera.json`);\n\
                 - `models/`: the object meshes (`obj_<id>.ply`, millimetres) and `models_info.json`;\n\
                 - `test/<scene>/`: `rgb/`, `depth/` (times `depth_scale` = millimetres), \
                 `mask/`, `mask_visib/`, `scene_gt.json`, `scene_gt_info.json`, `scene_camera.json`.\n\n",
            );
        }
        let _ = write!(
            readme,
            "`test_targets_bop19.json` lists the {n_targets} targets (image, object, instance \
             count). Write your estimates as a BOP19 results CSV, one row per estimate:\n\n\
             ```\n{}\n```\n\n\
             `R` is the row-major 3x3 rotation (model to camera), `t` the translation in \
             millimetres, `time` the seconds per image (`-1` if unknown). \
             `results_template.csv` has one row per target instance with an identity pose: \
             replace R and t. Rows naming a scene, image or object this split does not have are \
             refused by the study.\n",
            bop::results::RESULTS_HEADER
        );
        if !own.is_empty() {
            let _ = write!(
                readme,
                "\n`bico/<variant>.csv` are bico's own estimates of this split ({}), in the same \
                 format.\n",
                own.join(", ")
            );
        }
        std::fs::write(dst.join("README.md"), readme)
            .with_context(|| format!("writing {}", dst.display()))?;
        ids.push(id);
    }
    let mut top = format!(
        "# Study `{}`: its test splits as BOP datasets\n\n\
         One folder per study split (each with its own README):\n\n",
        s.study.name
    );
    for id in &ids {
        let _ = writeln!(top, "- `{id}/`");
    }
    let _ = write!(
        top,
        "\nRun your estimator on each folder's `test` split and write one BOP19 results CSV per \
         split, e.g. `results/mine_<split id>.csv`. Then add to the study recipe\n\n\
         ```toml\n[[evaluate.external]]\nname = \"mine\"\npath = \"results/mine_{{split}}.csv\"\n```\n\n\
         (`path` relative to the recipe's folder or absolute; `{{split}}` is replaced by each \
         split id above) and rerun `bico study --recipe RECIPE --out OUT` into the same study \
         folder: only the score and report stages run again.\n"
    );
    std::fs::write(out.join("README.md"), top)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext(path: &str) -> ExternalEstimator {
        ExternalEstimator {
            name: "mine".into(),
            path: path.into(),
        }
    }

    #[test]
    fn split_ids_and_files() {
        assert_eq!(
            split_id(Path::new("/o/data/noise_kinect_axial"), "test_noise2"),
            "noise_kinect_axial-test_noise2"
        );
        let e = ext("/r/mine_{split}.csv");
        assert_eq!(
            results_file(&e, "occlusion-test"),
            PathBuf::from("/r/mine_occlusion-test.csv")
        );
    }

    #[test]
    fn a_file_for_a_split_the_study_does_not_have_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let known: BTreeSet<String> = [
            "occlusion-test".to_string(),
            "mask_erode-test_mask0".to_string(),
        ]
        .into();
        // {split} in the file name.
        let pat = tmp
            .path()
            .join("mine_{split}.csv")
            .to_string_lossy()
            .into_owned();
        std::fs::write(tmp.path().join("mine_occlusion-test.csv"), "x").unwrap();
        std::fs::write(tmp.path().join("other.csv"), "x").unwrap();
        check_unknown_splits(&ext(&pat), &known).unwrap();
        std::fs::write(tmp.path().join("mine_occlusion-tset.csv"), "x").unwrap();
        let e = check_unknown_splits(&ext(&pat), &known)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mine_occlusion-tset.csv") && e.contains("\"occlusion-tset\""),
            "{e}"
        );
        // {split} in a folder name: only folders that hold the file count.
        let pat = tmp
            .path()
            .join("d/{split}/mine.csv")
            .to_string_lossy()
            .into_owned();
        std::fs::create_dir_all(tmp.path().join("d/occlusion-test")).unwrap();
        std::fs::create_dir_all(tmp.path().join("d/notes")).unwrap();
        std::fs::write(tmp.path().join("d/occlusion-test/mine.csv"), "x").unwrap();
        check_unknown_splits(&ext(&pat), &known).unwrap();
        std::fs::create_dir_all(tmp.path().join("d/mask_erode-test_mask9")).unwrap();
        std::fs::write(tmp.path().join("d/mask_erode-test_mask9/mine.csv"), "x").unwrap();
        let e = check_unknown_splits(&ext(&pat), &known)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mask_erode-test_mask9") && e.contains("does not have"),
            "{e}"
        );
    }
}
