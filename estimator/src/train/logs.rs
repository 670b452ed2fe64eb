//! The run's CSV logs: `RUN/log.csv` (every loss term of every optimiser step) and
//! `RUN/val.csv` (one validation summary per epoch), kept in memory and rewritten atomically at
//! the end of each epoch, so an interrupted run leaves whole files that end at its last
//! completed epoch. Reading them back (for resume) drops rows of epochs not yet completed.
//! This module must never decide what is logged: the loop does.

use std::fmt::Write as _;
use std::path::Path;

use crate::loss::LossTerms;

use super::validate::ValMetrics;
use super::TrainError;

/// Header of `RUN/log.csv`.
pub const LOG_HEADER: &str = "epoch,batch,total,pose,bcm_s,bcm_m,normal_s,normal_m,lr,seconds";
/// Header of `RUN/val.csv`.
pub const VAL_HEADER: &str =
    "epoch,adds_auc,adds_lt_2cm,add_s_auc,add_s_mean,adds_mean,instances,skipped,seconds";

/// One optimiser step: the instance-weighted mean of its micro-batches' terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRow {
    /// 0-based epoch.
    pub epoch: usize,
    /// 0-based step within the epoch.
    pub batch: usize,
    /// Loss terms (metres for the coordinate and pose terms).
    pub terms: LossTerms,
    /// Learning rate of the step.
    pub lr: f64,
    /// Wall time of the step (loading excluded), seconds.
    pub seconds: f64,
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
            "{},{},{},{},{},{},{},{},{:e},{:.4}",
            r.epoch,
            r.batch,
            t.total,
            t.pose,
            t.bcm_s,
            t.bcm_m,
            t.normal_s,
            t.normal_m,
            r.lr,
            r.seconds
        );
    }
    s
}

/// Renders the validation rows as CSV (header included).
pub fn val_csv(rows: &[ValMetrics]) -> String {
    let mut s = String::with_capacity(96 * (rows.len() + 1));
    s.push_str(VAL_HEADER);
    s.push('\n');
    for v in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{:.3}",
            v.epoch,
            v.adds_auc,
            v.adds_lt_2cm,
            v.add_s_auc,
            v.add_s_mean,
            v.adds_mean,
            v.instances,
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

/// Reads `log.csv` back, keeping the rows of epochs `< before_epoch`. A missing file is empty.
pub fn read_log(path: &Path, before_epoch: usize) -> Result<Vec<StepRow>, TrainError> {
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
        if f.len() != 10 {
            return Err(parse_err(path, i + 1, "expected 10 fields"));
        }
        let u = |j: usize| {
            f[j].parse::<usize>()
                .map_err(|_| parse_err(path, i + 1, "bad integer"))
        };
        let x = |j: usize| {
            f[j].parse::<f32>()
                .map_err(|_| parse_err(path, i + 1, "bad number"))
        };
        let d = |j: usize| {
            f[j].parse::<f64>()
                .map_err(|_| parse_err(path, i + 1, "bad number"))
        };
        let row = StepRow {
            epoch: u(0)?,
            batch: u(1)?,
            terms: LossTerms {
                total: x(2)?,
                pose: x(3)?,
                bcm_s: x(4)?,
                bcm_m: x(5)?,
                normal_s: x(6)?,
                normal_m: x(7)?,
            },
            lr: d(8)?,
            seconds: d(9)?,
        };
        if row.epoch < before_epoch {
            rows.push(row);
        }
    }
    Ok(rows)
}

/// Reads `val.csv` back, keeping the rows of epochs `< before_epoch`. A missing file is empty.
pub fn read_val(path: &Path, before_epoch: usize) -> Result<Vec<ValMetrics>, TrainError> {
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
        if f.len() != 9 {
            return Err(parse_err(path, i + 1, "expected 9 fields"));
        }
        let u = |j: usize| {
            f[j].parse::<usize>()
                .map_err(|_| parse_err(path, i + 1, "bad integer"))
        };
        let d = |j: usize| {
            f[j].parse::<f64>()
                .map_err(|_| parse_err(path, i + 1, "bad number"))
        };
        let v = ValMetrics {
            epoch: u(0)?,
            adds_auc: d(1)?,
            adds_lt_2cm: d(2)?,
            add_s_auc: d(3)?,
            add_s_mean: d(4)?,
            adds_mean: d(5)?,
            instances: u(6)?,
            skipped: u(7)?,
            seconds: d(8)?,
        };
        if v.epoch < before_epoch {
            rows.push(v);
        }
    }
    Ok(rows)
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
                terms,
                lr: 3e-5,
                seconds: 0.5,
            })
            .collect();
        let p = dir.path().join("log.csv");
        write(&p, &log_csv(&rows)).unwrap();
        let back = read_log(&p, 2).unwrap();
        assert_eq!(back, rows[..2].to_vec());
        let v = ValMetrics {
            epoch: 0,
            adds_auc: 91.5,
            adds_lt_2cm: 0.75,
            add_s_auc: 90.25,
            add_s_mean: f64::INFINITY,
            adds_mean: 0.012,
            instances: 4,
            skipped: 1,
            seconds: 0.25,
        };
        let pv = dir.path().join("val.csv");
        write(&pv, &val_csv(&[v])).unwrap();
        assert_eq!(read_val(&pv, 1).unwrap(), vec![v]);
        assert!(read_val(&pv, 0).unwrap().is_empty());
        assert!(read_log(&dir.path().join("missing.csv"), 5)
            .unwrap()
            .is_empty());
        std::fs::write(&p, format!("{LOG_HEADER}\n1,2,3\n")).unwrap();
        let err = read_log(&p, 9).unwrap_err().to_string();
        assert!(err.contains("log.csv") && err.contains("line 2"), "{err}");
    }
}
