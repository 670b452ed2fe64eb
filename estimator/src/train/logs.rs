//! The run's CSV logs: `RUN/log.csv` (every loss term of every optimiser step) and
//! `RUN/val.csv` (one row per validation point: every `val_every` steps and each epoch's end;
//! `full_*` columns empty when the full pipeline was not validated), kept in memory and
//! rewritten atomically at
//! the end of each epoch, so an interrupted run leaves whole files that end at its last
//! completed epoch. Reading them back (for resume) drops rows of epochs not yet completed.
//! This module must never decide what is logged: the loop does.

use std::fmt::Write as _;
use std::path::Path;

use super::loss::LossTerms;

use super::validate::{Accuracy, ValMetrics};
use super::TrainError;

/// Header of `RUN/log.csv`.
pub const LOG_HEADER: &str =
    "epoch,batch,step,total,pose,bcm_s,bcm_m,normal_s,normal_m,lr,seconds,instances";
/// Header of `RUN/val.csv`: PoseReg's figures, then the full pipeline's (`full_`).
pub const VAL_HEADER: &str = "epoch,step,adds_auc,adds_lt_2cm,add_s_auc,add_s_mean,adds_mean,\
add_s_lt_01d,nonsym_add_lt_01d,nonsym_rot_med_deg,sym_rot_med_deg,\
full_adds_auc,full_add_s_lt_01d,full_nonsym_add_lt_01d,full_nonsym_rot_med_deg,full_sym_rot_med_deg,\
instances,symmetric,skipped,seconds";

/// One optimiser step: the instance-weighted mean of its micro-batches' terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRow {
    /// 0-based epoch.
    pub epoch: usize,
    /// 0-based step within the epoch.
    pub batch: usize,
    /// 0-based step over the whole run.
    pub step: usize,
    /// Loss terms (metres for the coordinate and pose terms).
    pub terms: LossTerms,
    /// Learning rate of the step.
    pub lr: f64,
    /// Wall time of the step (loading excluded), seconds.
    pub seconds: f64,
    /// Instances in the step.
    pub instances: usize,
}

/// Renders the step rows as CSV (header included).
pub fn log_csv(rows: &[StepRow]) -> String {
    let mut s = String::with_capacity(64 * (rows.len() + 1));
    s.push_str(LOG_HEADER);
    s.push('\n');
    for r in rows {
        let t = &r.terms;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{:e},{:.4},{}",
            r.epoch,
            r.batch,
            r.step,
            t.total,
            t.pose,
            t.bcm_s,
            t.bcm_m,
            t.normal_s,
            t.normal_m,
            r.lr,
            r.seconds,
            r.instances
        );
    }
    s
}

/// Renders the validation rows as CSV (header included).
pub fn val_csv(rows: &[ValMetrics]) -> String {
    let mut s = String::with_capacity(192 * (rows.len() + 1));
    s.push_str(VAL_HEADER);
    s.push('\n');
    let acc = |a: &Accuracy| {
        format!(
            "{},{},{},{},{}",
            a.adds_auc,
            a.add_s_lt_01d,
            a.nonsym_add_lt_01d,
            a.nonsym_rot_med_deg,
            a.sym_rot_med_deg
        )
    };
    for v in rows {
        let p = &v.pose_reg;
        let full = v.full.as_ref().map_or_else(|| ",,,,".to_string(), acc);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{full},{},{},{},{:.3}",
            v.epoch,
            v.step,
            v.adds_auc,
            v.adds_lt_2cm,
            v.add_s_auc,
            v.add_s_mean,
            v.adds_mean,
            p.add_s_lt_01d,
            p.nonsym_add_lt_01d,
            p.nonsym_rot_med_deg,
            p.sym_rot_med_deg,
            v.instances,
            v.symmetric,
            v.skipped,
            v.seconds
        );
    }
    s
}

fn parse_err(path: &Path, line: usize, what: &str) -> TrainError {
    TrainError::Log {
        path: path.to_path_buf(),
        line,
        what: what.to_string(),
    }
}

/// One data line of a log CSV, with typed field access whose errors name the file and line.
struct Fields<'a> {
    f: Vec<&'a str>,
    path: &'a Path,
    line: usize,
}

impl Fields<'_> {
    fn usize(&self, j: usize) -> Result<usize, TrainError> {
        self.f[j]
            .parse()
            .map_err(|_| parse_err(self.path, self.line, "bad integer"))
    }
    fn f32(&self, j: usize) -> Result<f32, TrainError> {
        self.f[j]
            .parse()
            .map_err(|_| parse_err(self.path, self.line, "bad number"))
    }
    fn f64(&self, j: usize) -> Result<f64, TrainError> {
        self.f[j]
            .parse()
            .map_err(|_| parse_err(self.path, self.line, "bad number"))
    }
    fn empty(&self, j: usize) -> bool {
        self.f[j].is_empty()
    }
    fn accuracy(&self, j: usize) -> Result<Accuracy, TrainError> {
        Ok(Accuracy {
            adds_auc: self.f64(j)?,
            add_s_lt_01d: self.f64(j + 1)?,
            nonsym_add_lt_01d: self.f64(j + 2)?,
            nonsym_rot_med_deg: self.f64(j + 3)?,
            sym_rot_med_deg: self.f64(j + 4)?,
        })
    }
}

/// Reads the data lines of a log CSV (after its header) with `n` fields each through `row`,
/// keeping those whose epoch (`epoch_of`) is `< before_epoch`. A missing file is empty.
fn read_rows<T>(
    path: &Path,
    n: usize,
    before_epoch: usize,
    row: impl Fn(&Fields<'_>) -> Result<T, TrainError>,
    epoch_of: impl Fn(&T) -> usize,
) -> Result<Vec<T>, TrainError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(TrainError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != n {
            return Err(parse_err(path, i + 1, &format!("expected {n} fields")));
        }
        let r = row(&Fields {
            f,
            path,
            line: i + 1,
        })?;
        if epoch_of(&r) < before_epoch {
            rows.push(r);
        }
    }
    Ok(rows)
}

/// Reads `log.csv` back, keeping the rows of epochs `< before_epoch`. A missing file is empty.
pub fn read_log(path: &Path, before_epoch: usize) -> Result<Vec<StepRow>, TrainError> {
    read_rows(
        path,
        12,
        before_epoch,
        |f| {
            Ok(StepRow {
                epoch: f.usize(0)?,
                batch: f.usize(1)?,
                step: f.usize(2)?,
                terms: LossTerms {
                    total: f.f32(3)?,
                    pose: f.f32(4)?,
                    bcm_s: f.f32(5)?,
                    bcm_m: f.f32(6)?,
                    normal_s: f.f32(7)?,
                    normal_m: f.f32(8)?,
                },
                lr: f.f64(9)?,
                seconds: f.f64(10)?,
                instances: f.usize(11)?,
            })
        },
        |r| r.epoch,
    )
}

/// Reads `val.csv` back, keeping the rows of epochs `< before_epoch`. A missing file is empty.
pub fn read_val(path: &Path, before_epoch: usize) -> Result<Vec<ValMetrics>, TrainError> {
    read_rows(
        path,
        20,
        before_epoch,
        |f| {
            Ok(ValMetrics {
                epoch: f.usize(0)?,
                step: f.usize(1)?,
                adds_auc: f.f64(2)?,
                adds_lt_2cm: f.f64(3)?,
                add_s_auc: f.f64(4)?,
                add_s_mean: f.f64(5)?,
                adds_mean: f.f64(6)?,
                // PoseReg's ADD-S AUC is column 2; its other figures follow the means.
                pose_reg: Accuracy {
                    adds_auc: f.f64(2)?,
                    add_s_lt_01d: f.f64(7)?,
                    nonsym_add_lt_01d: f.f64(8)?,
                    nonsym_rot_med_deg: f.f64(9)?,
                    sym_rot_med_deg: f.f64(10)?,
                },
                full: if f.empty(11) {
                    None
                } else {
                    Some(f.accuracy(11)?)
                },
                instances: f.usize(16)?,
                symmetric: f.usize(17)?,
                skipped: f.usize(18)?,
                seconds: f.f64(19)?,
            })
        },
        |v| v.epoch,
    )
}

/// Writes `text` to `path` atomically.
pub fn write(path: &Path, text: &str) -> Result<(), TrainError> {
    bico_dataset::io::write_atomic(path, text.as_bytes()).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_round_trip_and_truncate_by_epoch() {
        let dir = tempfile::tempdir().unwrap();
        let terms = LossTerms {
            total: 0.123_456_78,
            pose: 1e-7,
            bcm_s: 0.5,
            bcm_m: 0.25,
            normal_s: 1.5,
            normal_m: 0.1,
        };
        let rows: Vec<StepRow> = (0..3)
            .map(|e| StepRow {
                epoch: e,
                batch: e * 2,
                step: e * 7 + 1,
                terms,
                lr: 3e-5,
                seconds: 0.5,
                instances: 8,
            })
            .collect();
        let p = dir.path().join("log.csv");
        write(&p, &log_csv(&rows)).unwrap();
        let back = read_log(&p, 2).unwrap();
        assert_eq!(back, rows[..2].to_vec());
        let acc = Accuracy {
            adds_auc: 91.5,
            add_s_lt_01d: 0.5,
            nonsym_add_lt_01d: 0.25,
            nonsym_rot_med_deg: 12.5,
            sym_rot_med_deg: 3.75,
        };
        let v = ValMetrics {
            epoch: 0,
            step: 40,
            adds_auc: 91.5,
            adds_lt_2cm: 0.75,
            add_s_auc: 90.25,
            add_s_mean: f64::INFINITY,
            adds_mean: 0.012,
            pose_reg: acc,
            full: Some(Accuracy {
                nonsym_add_lt_01d: 0.5,
                ..acc
            }),
            instances: 4,
            symmetric: 2,
            skipped: 1,
            seconds: 0.25,
        };
        let no_full = ValMetrics {
            epoch: 0,
            step: 20,
            full: None,
            ..v
        };
        let pv = dir.path().join("val.csv");
        write(&pv, &val_csv(&[no_full, v])).unwrap();
        assert_eq!(read_val(&pv, 1).unwrap(), vec![no_full, v]);
        assert!(read_val(&pv, 0).unwrap().is_empty());
        assert!(read_log(&dir.path().join("missing.csv"), 5)
            .unwrap()
            .is_empty());
        std::fs::write(&p, format!("{LOG_HEADER}\n1,2,3\n")).unwrap();
        let err = read_log(&p, 9).unwrap_err().to_string();
        assert!(err.contains("log.csv") && err.contains("line 2"), "{err}");
    }
}
