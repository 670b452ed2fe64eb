//! The BOP19 results CSV: `scene_id,im_id,obj_id,score,R,t,time`, one pose estimate per row.
//!
//! `R` is 9 space-separated numbers (row-major), `t` 3 numbers in **mm**, `time` seconds per image
//! (−1 = unknown). In memory an [`Estimate`] holds a [`Pose`] in metres. Header handling: the
//! header line is expected, but as in the toolkit's `load_bop_results` a file whose first line is
//! a data row is accepted too; any other first line is an error, and so is a file with no line at
//! all (not even the header). `time` must be >= 0 or exactly −1 (unknown); other negative times
//! are an error. Numbers are written with Rust's
//! shortest round-trip formatting, so a written file reads back to the same mm values. Errors
//! name the file, the line and the column; this module never panics on file content.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use crate::pose::{mat3_to_row_major, Pose};

use super::BopError;

/// The BOP19 header line.
pub const RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

const COLUMNS: [&str; 7] = ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"];

/// One pose estimate of a results file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence (higher is better).
    pub score: f64,
    /// Model-to-camera pose, metres.
    pub pose: Pose,
    /// Run time for the whole image, seconds; −1 when unknown.
    pub time: f64,
}

/// An image whose estimates disagree on `time` by more than 1 ms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeInconsistency {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Smallest time given, seconds.
    pub min: f64,
    /// Largest time given, seconds.
    pub max: f64,
}

fn csv_err(file: &Path, line: u64, problem: impl Into<String>) -> BopError {
    BopError::Csv {
        file: file.to_path_buf(),
        line: line as usize,
        problem: problem.into(),
    }
}

fn parse_floats<const N: usize>(s: &str) -> Option<[f64; N]> {
    let mut out = [0.0; N];
    let mut it = s.split_ascii_whitespace();
    for o in out.iter_mut() {
        *o = it.next()?.parse().ok()?;
    }
    it.next().is_none().then_some(out)
}

/// Parses results CSV bytes (`file` only names the file in errors).
pub fn parse_results(file: &Path, bytes: &[u8]) -> Result<Vec<Estimate>, BopError> {
    Ok(parse_results_lines(file, bytes)?
        .into_iter()
        .map(|(_, e)| e)
        .collect())
}

/// Like [`parse_results`], with each estimate's 1-based line number in the file (for messages
/// that name the row).
pub fn parse_results_lines(file: &Path, bytes: &[u8]) -> Result<Vec<(u64, Estimate)>, BopError> {
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(csv_err(
            file,
            1,
            format!("empty file: expected the header `{RESULTS_HEADER}` and one row per estimate"),
        ));
    }
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let mut rec = csv::StringRecord::new();
    let mut out = Vec::new();
    let mut first = true;
    loop {
        match rdr.read_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line());
                return Err(csv_err(file, line, e.to_string()));
            }
        }
        let line = rec.position().map_or(0, |p| p.line());
        if first {
            first = false;
            if rec.iter().eq(COLUMNS.iter().copied()) {
                continue;
            }
            if rec.get(0).is_none_or(|f| f.parse::<u32>().is_err()) {
                return Err(csv_err(
                    file,
                    line,
                    format!("expected the header `{RESULTS_HEADER}` or a data row"),
                ));
            }
        }
        if rec.len() != 7 {
            return Err(csv_err(
                file,
                line,
                format!("expected 7 columns ({RESULTS_HEADER}), found {}", rec.len()),
            ));
        }
        let col = |i: usize, what: &str| {
            csv_err(
                file,
                line,
                format!("column {} `{}`: {what}: {:?}", i + 1, COLUMNS[i], &rec[i]),
            )
        };
        let int = |i: usize| rec[i].parse::<u32>().map_err(|_| col(i, "not an integer"));
        let (scene_id, im_id, obj_id) = (int(0)?, int(1)?, int(2)?);
        let num = |i: usize| -> Result<f64, BopError> {
            let v: f64 = rec[i].parse().map_err(|_| col(i, "not a number"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(col(i, "not finite"))
            }
        };
        let score = num(3)?;
        let time = num(6)?;
        if time < 0.0 && time != -1.0 {
            return Err(col(
                6,
                "negative time (seconds per image; only -1, meaning unknown, may be negative)",
            ));
        }
        let r: [f64; 9] = parse_floats(&rec[4]).ok_or_else(|| col(4, "expected 9 numbers"))?;
        let t: [f64; 3] = parse_floats(&rec[5]).ok_or_else(|| col(5, "expected 3 numbers"))?;
        if !r.iter().all(|x| x.is_finite()) {
            return Err(col(4, "non-finite rotation (NaN pose)"));
        }
        if !t.iter().all(|x| x.is_finite()) {
            return Err(col(5, "non-finite translation (NaN pose)"));
        }
        let pose = Pose::from_bop(&r, &t).map_err(|e| col(4, &e.to_string()))?;
        let (err, det) = (pose.orthonormality_error(), pose.r.determinant());
        if err > super::scene::NOT_A_ROTATION || det <= 0.0 {
            return Err(col(
                4,
                &format!("not a rotation matrix (max |R R^T - I| = {err:.3e}, det = {det:.4})"),
            ));
        }
        out.push((
            line,
            Estimate {
                scene_id,
                im_id,
                obj_id,
                score,
                pose,
                time,
            },
        ));
    }
    Ok(out)
}

/// Reads a BOP19 results CSV. Poses come back in metres.
pub fn read_results(path: &Path) -> Result<Vec<Estimate>, BopError> {
    let bytes = std::fs::read(path).map_err(|e| BopError::io(path, e))?;
    parse_results(path, &bytes)
}

/// Reads a BOP19 results CSV with each estimate's line number (see [`parse_results_lines`]).
pub fn read_results_lines(path: &Path) -> Result<Vec<(u64, Estimate)>, BopError> {
    let bytes = std::fs::read(path).map_err(|e| BopError::io(path, e))?;
    parse_results_lines(path, &bytes)
}

/// The CSV text of `estimates`, header included.
pub fn results_to_string(estimates: &[Estimate]) -> String {
    let mut s = String::with_capacity(64 + estimates.len() * 200);
    s.push_str(RESULTS_HEADER);
    s.push('\n');
    for e in estimates {
        let r = mat3_to_row_major(&e.pose.r);
        let t = (e.pose.t * 1e3).to_array();
        let _ = write!(s, "{},{},{},{},", e.scene_id, e.im_id, e.obj_id, e.score);
        for (i, x) in r.iter().enumerate() {
            let _ = write!(s, "{}{x}", if i > 0 { " " } else { "" });
        }
        s.push(',');
        for (i, x) in t.iter().enumerate() {
            let _ = write!(s, "{}{x}", if i > 0 { " " } else { "" });
        }
        let _ = writeln!(s, ",{}", e.time);
    }
    s
}

/// Writes a BOP19 results CSV atomically (translation converted to mm). Non-finite numbers are
/// refused, naming the row (1-based data row + 1 for the header = the file line).
pub fn write_results(path: &Path, estimates: &[Estimate]) -> Result<(), BopError> {
    for (i, e) in estimates.iter().enumerate() {
        if !e.pose.is_finite() || !e.score.is_finite() || !e.time.is_finite() {
            return Err(csv_err(
                path,
                i as u64 + 2,
                "non-finite pose, score or time",
            ));
        }
    }
    crate::io::write_atomic(path, results_to_string(estimates).as_bytes())
        .map_err(|e| BopError::io(path, e))
}

/// Images whose estimates disagree on `time` by more than 1 ms (BOP requires one time per
/// image), sorted by (scene_id, im_id).
pub fn check_times(estimates: &[Estimate]) -> Vec<TimeInconsistency> {
    let mut range: BTreeMap<(u32, u32), (f64, f64)> = BTreeMap::new();
    for e in estimates {
        let r = range
            .entry((e.scene_id, e.im_id))
            .or_insert((e.time, e.time));
        r.0 = r.0.min(e.time);
        r.1 = r.1.max(e.time);
    }
    range
        .into_iter()
        .filter(|(_, (lo, hi))| hi - lo > 1e-3)
        .map(|((scene_id, im_id), (min, max))| TimeInconsistency {
            scene_id,
            im_id,
            min,
            max,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};
    use proptest::prelude::*;

    fn est(scene: u32, im: u32, obj: u32, time: f64) -> Estimate {
        Estimate {
            scene_id: scene,
            im_id: im,
            obj_id: obj,
            score: 0.123456789012345,
            pose: Pose::new(
                DMat3::from_euler(glam::EulerRot::ZYX, 0.1 * obj as f64, 0.2, -0.3),
                DVec3::new(0.0123456789, -0.1, 0.987654321),
            ),
            time,
        }
    }

    proptest! {
        #[test]
        fn round_trip_full_precision(a in -3.0f64..3.0, b in -3.0f64..3.0, tx in -1.0f64..1.0,
                                     tz in 0.1f64..3.0, score in 0.0f64..1.0, time in 0.0f64..10.0) {
            let d = tempfile::tempdir().unwrap();
            let p = d.path().join("m_lmo-test.csv");
            let e = Estimate {
                scene_id: 2, im_id: 1144, obj_id: 5, score,
                pose: Pose::new(DMat3::from_euler(glam::EulerRot::XYZ, a, b, 0.5), DVec3::new(tx, -0.2, tz)),
                time,
            };
            write_results(&p, &[e, est(2, 1144, 6, time)]).unwrap();
            let back = read_results(&p).unwrap();
            prop_assert_eq!(back.len(), 2);
            prop_assert_eq!(back[0].pose.r, e.pose.r);
            prop_assert_eq!(back[0].score, e.score);
            prop_assert_eq!(back[0].time, e.time);
            prop_assert!((back[0].pose.t - e.pose.t).length() < 1e-15);
            // The mm numbers in the file round-trip exactly.
            prop_assert_eq!(results_to_string(&back), results_to_string(&[
                Estimate { pose: Pose::from_bop(&mat3_to_row_major(&e.pose.r), &(e.pose.t * 1e3).to_array()).unwrap(), ..e },
                back[1],
            ]));
        }
    }

    #[test]
    fn headerless_is_accepted_other_first_lines_are_not() {
        let body = "2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,0.25\n";
        let p = Path::new("r.csv");
        let a = parse_results(p, format!("{RESULTS_HEADER}\n{body}").as_bytes()).unwrap();
        let b = parse_results(p, body.as_bytes()).unwrap();
        assert_eq!(a, b);
        assert_eq!(a[0].pose.t, DVec3::new(0.01, 0.02, 1.0));
        let e = parse_results(p, format!("scene,im,obj,score,R,t,time\n{body}").as_bytes())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("r.csv") && e.contains("line 1") && e.contains("header"),
            "{e}"
        );
    }

    #[test]
    fn malformed_rows_name_line_and_column() {
        let p = Path::new("bad.csv");
        let good = "2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,0.25";
        let cases = [
            ("2,3,1,0.5,1 0 0 0 1 0 0 0,10 20 1000,0.25", "column 5 `R`"),
            (
                "2,3,x,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,0.25",
                "column 3 `obj_id`",
            ),
            ("2,3,1,0.5,1 0 0 0 NaN 0 0 0 1,10 20 1000,0.25", "NaN pose"),
            ("2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 nan 1000,0.25", "NaN pose"),
            ("2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000", "7 columns"),
            ("2,3,1,inf,1 0 0 0 1 0 0 0 1,10 20 1000,0.25", "`score`"),
            (
                "2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,-0.25",
                "`time`: negative",
            ),
            (
                "2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,-2",
                "`time`: negative",
            ),
        ];
        for (row, want) in cases {
            let text = format!("{RESULTS_HEADER}\n{good}\n{row}\n");
            let e = parse_results(p, text.as_bytes()).unwrap_err().to_string();
            assert!(
                e.contains("bad.csv") && e.contains("line 3") && e.contains(want),
                "{row}: {e}"
            );
        }
    }

    #[test]
    fn empty_files_are_refused_unknown_time_is_not() {
        let p = Path::new("empty.csv");
        for text in ["", "\n", "  \n\n"] {
            let e = parse_results(p, text.as_bytes()).unwrap_err().to_string();
            assert!(
                e.contains("empty.csv") && e.contains("line 1") && e.contains("empty file"),
                "{text:?}: {e}"
            );
        }
        // A header alone is a valid file with no estimates; -1 is the "unknown" time.
        assert!(parse_results(p, RESULTS_HEADER.as_bytes())
            .unwrap()
            .is_empty());
        let ok = format!("{RESULTS_HEADER}\n2,3,1,0.5,1 0 0 0 1 0 0 0 1,10 20 1000,-1\n");
        let rows = parse_results_lines(p, ok.as_bytes()).unwrap();
        assert_eq!((rows[0].0, rows[0].1.time), (2, -1.0));
    }

    #[test]
    fn time_consistency() {
        let es = [
            est(1, 1, 1, 0.5),
            est(1, 1, 2, 0.5005),
            est(1, 2, 1, 0.5),
            est(1, 2, 3, 0.6),
            est(2, 2, 1, -1.0),
        ];
        let bad = check_times(&es);
        assert_eq!(bad.len(), 1);
        assert_eq!((bad[0].scene_id, bad[0].im_id), (1, 2));
        assert_eq!((bad[0].min, bad[0].max), (0.5, 0.6));
    }
}
