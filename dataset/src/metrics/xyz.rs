//! A reader for YCB-Video `points.xyz` point sets (one `x y z` per line), the ADD(-S) points of
//! PoseCNN / DenseFusion. BOP has no such file kind, so it lives with the metrics.

use std::path::Path;

use glam::{DVec3, Vec3};

use super::MetricsError;

/// The scale from millimetres (the shared data's `*_points.xyz`) to metres.
pub const MM_TO_M: f64 = 1e-3;

/// Reads a whitespace-separated `x y z` file and returns the points times `scale_to_m` (metres):
/// pass [`MM_TO_M`] for a file in millimetres, `1.0` for the original YCB-Video `points.xyz`.
/// Blank lines are skipped; anything else that is not three finite numbers is an error naming
/// the file and the 1-based line. The YCB-Video toolbox uses the first 2620 points: truncate the
/// result.
pub fn read_xyz(path: &Path, scale_to_m: f64) -> Result<Vec<Vec3>, MetricsError> {
    Ok(read_xyz_f64(path, scale_to_m)?
        .iter()
        .map(|p| p.as_vec3())
        .collect())
}

/// [`read_xyz`] in f64: the numbers as written, times `scale_to_m` in f64 (what scoring uses).
pub fn read_xyz_f64(path: &Path, scale_to_m: f64) -> Result<Vec<DVec3>, MetricsError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let parse_err = |message: String| MetricsError::Parse {
            path: path.to_path_buf(),
            line: i + 1,
            message,
        };
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 3 {
            return Err(parse_err(format!(
                "expected 3 numbers, found {} fields",
                fields.len()
            )));
        }
        let mut v = [0.0f64; 3];
        for (k, f) in fields.iter().enumerate() {
            let x: f64 = f
                .parse()
                .map_err(|_| parse_err(format!("field {} is not a number: {f:?}", k + 1)))?;
            if !x.is_finite() {
                return Err(parse_err(format!("field {} is not finite: {f:?}", k + 1)));
            }
            v[k] = x * scale_to_m;
        }
        out.push(DVec3::from_array(v));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{add, adds, AddsDirection};
    use crate::pose::Pose;
    use glam::{DMat3, DVec3};

    #[test]
    fn reads_and_reports_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("points.xyz");
        std::fs::write(&p, "1 2 3\n\n-4.5 0 1e1\n").unwrap();
        let pts = read_xyz(&p, MM_TO_M).unwrap();
        assert_eq!(pts.len(), 2);
        assert!((pts[1] - Vec3::new(-0.0045, 0.0, 0.01)).length() < 1e-9);
        std::fs::write(&p, "1 2 3\n1 2\n").unwrap();
        match read_xyz(&p, 1.0) {
            Err(MetricsError::Parse { line, path, .. }) => {
                assert_eq!(line, 2);
                assert_eq!(path, p);
            }
            other => panic!("unexpected {other:?}"),
        }
        std::fs::write(&p, "1 nan 3\n").unwrap();
        assert!(matches!(
            read_xyz(&p, 1.0),
            Err(MetricsError::Parse { line: 1, .. })
        ));
        let missing = dir.path().join("none.xyz");
        let e = read_xyz(&missing, 1.0).unwrap_err();
        assert!(e.to_string().contains("none.xyz"), "{e}");
    }

    #[test]
    fn real_ycbv_points() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let path = root.join("ycbv/models/obj_000001_points.xyz");
        let mut pts = read_xyz(&path, MM_TO_M).unwrap();
        pts.truncate(2620);
        assert_eq!(pts.len(), 2620);
        // 002_master_chef_can is about 10 cm wide and 14 cm tall: the points are in metres.
        let extent = pts.iter().fold(0.0f32, |m, p| m.max(p.abs().max_element()));
        assert!(extent > 0.03 && extent < 0.2, "extent {extent} m");
        let gt = Pose::new(
            DMat3::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 2.0),
            DVec3::new(0.05, -0.02, 0.9),
        );
        for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
            assert!(adds(&pts, &gt, &gt, dir) < 1e-9);
        }
        let est = Pose::new(
            gt.r * DMat3::from_axis_angle(DVec3::new(0.2, 0.9, -0.4).normalize(), 0.15),
            gt.t + DVec3::new(0.004, -0.006, 0.01),
        );
        let a = add(&pts, &est, &gt);
        let s = adds(&pts, &est, &gt, AddsDirection::GtToEst);
        assert!(s > 0.0 && s <= a, "ADD-S {s} vs ADD {a}");
    }
}
