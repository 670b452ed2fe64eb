//! A summary of an opened dataset: splits, scenes, frames, objects, instances per object and the
//! visible-fraction histogram. Serialisable (for `--json` output) and printable as a table.
//!
//! Reads only the scene JSON files (every scene is touched), never an image. Diameters are
//! reported in **metres**.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use super::reader::Dataset;
use super::BopError;

/// Per-split counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitSummary {
    /// Split name.
    pub name: String,
    /// Number of scenes.
    pub scenes: usize,
    /// Number of frames.
    pub frames: usize,
    /// Number of GT instances.
    pub instances: usize,
}

/// Per-object counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectSummary {
    /// BOP object id.
    pub obj_id: u32,
    /// Diameter from `models_info.json`, metres (None when the object is not listed there).
    pub diameter_m: Option<f64>,
    /// GT instances over all splits.
    pub instances: usize,
}

/// The summary of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Splits.
    pub splits: Vec<SplitSummary>,
    /// Total scenes.
    pub scenes: usize,
    /// Total frames.
    pub frames: usize,
    /// Objects: every id in models_info.json or in some scene_gt.json.
    pub objects: Vec<ObjectSummary>,
    /// Visible-fraction histogram over instances with `scene_gt_info`: bin i counts
    /// `visib_fract` in `[i/10, (i+1)/10)`, the last bin including 1.0.
    pub visib_hist: [u64; 10],
    /// Instances counted in `visib_hist`.
    pub visib_counted: u64,
    /// Rotations that are not orthonormal (see `scene::ORTHONORMALITY_TOLERANCE`).
    pub non_orthonormal_rotations: usize,
}

/// The histogram bin (0..10) of a visible fraction; values outside [0, 1] are clamped.
pub fn visib_bin(v: f64) -> usize {
    ((v.clamp(0.0, 1.0) * 10.0).floor() as usize).min(9)
}

/// Summarises `ds`, reading every scene's JSON files.
pub fn summarize(ds: &Dataset) -> Result<Summary, BopError> {
    let mut objects: BTreeMap<u32, ObjectSummary> = BTreeMap::new();
    if let Some(mi) = ds.models_info() {
        for (&id, info) in mi {
            objects.insert(
                id,
                ObjectSummary {
                    obj_id: id,
                    diameter_m: Some(info.diameter * 1e-3),
                    instances: 0,
                },
            );
        }
    }
    let mut s = Summary {
        splits: Vec::new(),
        scenes: 0,
        frames: 0,
        objects: Vec::new(),
        visib_hist: [0; 10],
        visib_counted: 0,
        non_orthonormal_rotations: 0,
    };
    for split in ds.splits() {
        let mut sp = SplitSummary {
            name: split.name().to_string(),
            scenes: split.scenes().len(),
            frames: 0,
            instances: 0,
        };
        for scene in split.scenes() {
            let frames = scene.frame_ids()?;
            sp.frames += frames.len();
            s.non_orthonormal_rotations += scene.gt_stats()?.non_orthonormal;
            for &im in frames {
                let gt = scene.gt(im)?;
                sp.instances += gt.len();
                for g in gt {
                    objects
                        .entry(g.obj_id)
                        .or_insert(ObjectSummary {
                            obj_id: g.obj_id,
                            diameter_m: None,
                            instances: 0,
                        })
                        .instances += 1;
                }
                for i in scene.gt_info(im)?.unwrap_or(&[]) {
                    s.visib_hist[visib_bin(i.visib_fract)] += 1;
                    s.visib_counted += 1;
                }
            }
        }
        s.scenes += sp.scenes;
        s.frames += sp.frames;
        s.splits.push(sp);
    }
    s.objects = objects.into_values().collect();
    Ok(s)
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<16} {:>7} {:>9} {:>10}",
            "split", "scenes", "frames", "instances"
        )?;
        for s in &self.splits {
            writeln!(
                f,
                "{:<16} {:>7} {:>9} {:>10}",
                s.name, s.scenes, s.frames, s.instances
            )?;
        }
        writeln!(
            f,
            "{:<16} {:>7} {:>9} {:>10}",
            "total",
            self.scenes,
            self.frames,
            self.splits.iter().map(|s| s.instances).sum::<usize>()
        )?;
        writeln!(f)?;
        writeln!(
            f,
            "{:>7} {:>13} {:>10}",
            "obj_id", "diameter (m)", "instances"
        )?;
        for o in &self.objects {
            let d = o
                .diameter_m
                .map_or_else(|| "-".to_string(), |d| format!("{d:.6}"));
            writeln!(f, "{:>7} {:>13} {:>10}", o.obj_id, d, o.instances)?;
        }
        writeln!(f)?;
        if self.visib_counted == 0 {
            writeln!(f, "visib_fract: no scene_gt_info")?;
        } else {
            writeln!(f, "visib_fract ({} instances):", self.visib_counted)?;
            for (i, n) in self.visib_hist.iter().enumerate() {
                let bar = "#".repeat(((*n * 40) / self.visib_counted.max(1)) as usize);
                writeln!(
                    f,
                    "  [{:.1}, {:.1}{} {:>7} {bar}",
                    i as f64 / 10.0,
                    (i + 1) as f64 / 10.0,
                    if i == 9 { "]" } else { ")" },
                    n
                )?;
            }
        }
        if self.non_orthonormal_rotations > 0 {
            writeln!(
                f,
                "non-orthonormal GT rotations: {}",
                self.non_orthonormal_rotations
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins() {
        assert_eq!(visib_bin(0.0), 0);
        assert_eq!(visib_bin(0.0999), 0);
        assert_eq!(visib_bin(0.1), 1);
        assert_eq!(visib_bin(0.95), 9);
        assert_eq!(visib_bin(1.0), 9);
        assert_eq!(visib_bin(1.3), 9);
        assert_eq!(visib_bin(-0.2), 0);
    }

    #[test]
    fn real_data_summaries() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let lmo = summarize(&Dataset::open(&root.join("lmo")).unwrap()).unwrap();
        assert_eq!((lmo.scenes, lmo.frames), (1, 6));
        // 3 frames x 8 + 2 x 7 + 1 x 6.
        assert_eq!(lmo.splits[0].instances, 44);
        assert_eq!(lmo.objects.len(), 8);
        let glue = lmo.objects.iter().find(|o| o.obj_id == 11).unwrap();
        assert_eq!(glue.instances, 3);
        assert!((glue.diameter_m.unwrap() - 0.175889334).abs() < 1e-9);
        assert_eq!(lmo.visib_counted, 0);
        assert!(lmo.non_orthonormal_rotations > 0);

        let ycbv = summarize(&Dataset::open(&root.join("ycbv")).unwrap()).unwrap();
        assert_eq!((ycbv.scenes, ycbv.frames), (6, 11));
        assert_eq!(ycbv.splits[0].instances, 48);
        assert_eq!(ycbv.visib_counted, 48);
        assert_eq!(ycbv.visib_hist.iter().sum::<u64>(), 48);
        let table = ycbv.to_string();
        assert!(table.contains("test") && table.contains("48"), "{table}");
        let json = serde_json::to_value(&ycbv).unwrap();
        assert_eq!(json["frames"], 11);
    }
}
