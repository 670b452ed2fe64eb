//! JSON reading with errors that name the file, and writing in the BOP toolkit's style
//! (`inout.save_json`): a top-level `{`, one `"key": value` line per entry in sorted key order,
//! each value compact with sorted keys.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::BopError;

/// Reads and parses a JSON file; errors name the file, and the line and column of a syntax error.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, BopError> {
    let bytes = std::fs::read(path).map_err(|e| BopError::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| BopError::Json {
        file: path.to_path_buf(),
        source: e,
    })
}

/// Serialises `value` (which must serialise to a JSON object) in BOP style, as a string.
pub fn to_bop_style_string<T: Serialize>(value: &T) -> Result<String, serde_json::Error> {
    // Going through serde_json::Value sorts keys (serde_json's map is a BTreeMap), but numeric
    // keys must be sorted as numbers, as the toolkit does after converting them to int.
    let v = serde_json::to_value(value)?;
    let serde_json::Value::Object(map) = v else {
        return serde_json::to_string(&v);
    };
    let mut entries: Vec<(&String, &serde_json::Value)> = map.iter().collect();
    entries.sort_by(|a, b| match (a.0.parse::<i64>(), b.0.parse::<i64>()) {
        (Ok(x), Ok(y)) => x.cmp(&y),
        _ => a.0.cmp(b.0),
    });
    let mut out = String::from("{\n");
    for (i, (k, v)) in entries.iter().enumerate() {
        out.push_str("  ");
        out.push_str(&serde_json::to_string(k)?);
        out.push_str(": ");
        write_python_style(v, &mut out)?;
        if i + 1 < entries.len() {
            out.push(',');
        }
        out.push('\n');
    }
    out.push('}');
    Ok(out)
}

/// Writes one value compactly with Python's default separators (`", "` and `": "`), keys sorted.
fn write_python_style(v: &serde_json::Value, out: &mut String) -> Result<(), serde_json::Error> {
    use serde_json::Value;
    match v {
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_python_style(x, out)?;
            }
            out.push(']');
        }
        Value::Object(m) => {
            out.push('{');
            for (i, (k, x)) in m.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                out.push_str(&serde_json::to_string(k)?);
                out.push_str(": ");
                write_python_style(x, out)?;
            }
            out.push('}');
        }
        other => out.push_str(&serde_json::to_string(other)?),
    }
    Ok(())
}

/// Writes `value` in BOP style, atomically.
pub fn write_json_bop_style<T: Serialize>(path: &Path, value: &T) -> Result<(), BopError> {
    let s = to_bop_style_string(value).map_err(|e| BopError::Json {
        file: path.to_path_buf(),
        source: e,
    })?;
    crate::io::write_atomic(path, s.as_bytes()).map_err(|e| BopError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn bop_style_layout() {
        let mut m: BTreeMap<String, serde_json::Value> = BTreeMap::new();
        m.insert(
            "10".into(),
            serde_json::json!({"b": [1, 2], "a": "x, y: z"}),
        );
        m.insert("9".into(), serde_json::json!([1.5]));
        let s = to_bop_style_string(&m).unwrap();
        assert_eq!(
            s,
            "{\n  \"9\": [1.5],\n  \"10\": {\"a\": \"x, y: z\", \"b\": [1, 2]}\n}"
        );
        let back: BTreeMap<String, serde_json::Value> = serde_json::from_str(&s).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn malformed_json_names_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt.json");
        std::fs::write(&p, "{\"1\": [").unwrap();
        let e = read_json::<serde_json::Value>(&p).unwrap_err().to_string();
        assert!(e.contains("scene_gt.json") && e.contains("line 1"), "{e}");
    }
}
