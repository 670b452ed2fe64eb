//! Two studies side by side (`bico study --compare A B`): every number both `results.json`
//! files share (same sweep, bin label, variant and metric), A, B and B − A, plus the recipe keys
//! that differ. Reads nothing itself; the caller loads both records.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use serde::Serialize;

use super::markdown::fmt_interval;
use crate::study::results::{Interval, StudyResults};
use crate::study::stats::Metric;

/// One number of both studies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareRow {
    /// Sweep name.
    pub sweep: String,
    /// Bin label (`all` for the pooled sweep).
    pub bin: String,
    /// Variant.
    pub variant: String,
    /// Metric key.
    pub metric: String,
    /// Study A's figure.
    pub a: Interval,
    /// Study B's figure.
    pub b: Interval,
    /// `b − a`, percentage points.
    pub diff: f64,
    /// True when the two 95 % intervals do not overlap (a conservative sign of a real change).
    pub disjoint: bool,
}

/// Everything [`compare`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Study A's name and git revision.
    pub a: (String, String),
    /// Study B's name and git revision.
    pub b: (String, String),
    /// Recipe keys (dotted paths) whose values differ.
    pub recipe_differences: Vec<String>,
    /// The shared numbers.
    pub rows: Vec<CompareRow>,
}

fn diff_values(a: &serde_json::Value, b: &serde_json::Value, path: &str, out: &mut Vec<String>) {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => diff_values(u, v, &p, out),
                    _ => out.push(p),
                }
            }
        }
        _ if a != b => out.push(path.to_string()),
        _ => {}
    }
}

/// Pairs every figure the two studies share.
pub fn compare(a: &StudyResults, b: &StudyResults) -> Comparison {
    let mut rows = Vec::new();
    for sa in &a.sweeps {
        let Some(sb) = b.sweeps.iter().find(|s| s.name == sa.name) else {
            continue;
        };
        let bins_a = sa
            .bins
            .iter()
            .map(|x| (x.label.clone(), &x.cells))
            .chain(std::iter::once(("all".to_string(), &sa.pooled)));
        for (label, cells_a) in bins_a {
            let cells_b = if label == "all" {
                Some(&sb.pooled)
            } else {
                sb.bins.iter().find(|x| x.label == label).map(|x| &x.cells)
            };
            let Some(cells_b) = cells_b else { continue };
            for ca in cells_a {
                let Some(cb) = cells_b.iter().find(|c| c.variant == ca.variant) else {
                    continue;
                };
                for m in Metric::ALL {
                    let (ia, ib) = (*m.of(&ca.metrics), *m.of(&cb.metrics));
                    if ia.n == 0 || ib.n == 0 {
                        continue;
                    }
                    rows.push(CompareRow {
                        sweep: sa.name.clone(),
                        bin: label.clone(),
                        variant: ca.variant.clone(),
                        metric: m.key().to_string(),
                        a: ia,
                        b: ib,
                        diff: ib.value - ia.value,
                        disjoint: ia.hi < ib.lo || ib.hi < ia.lo,
                    });
                }
            }
        }
    }
    let mut recipe_differences = Vec::new();
    diff_values(&a.recipe, &b.recipe, "", &mut recipe_differences);
    Comparison {
        a: (a.name.clone(), a.git_rev.clone()),
        b: (b.name.clone(), b.git_rev.clone()),
        recipe_differences,
        rows,
    }
}

/// The comparison as markdown.
pub fn render_comparison(c: &Comparison) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Study comparison\n\nA: {} (git `{}`)  \nB: {} (git `{}`)\n",
        c.a.0, c.a.1, c.b.0, c.b.1
    );
    if c.recipe_differences.is_empty() {
        let _ = writeln!(s, "The recipes are identical.\n");
    } else {
        let _ = writeln!(
            s,
            "Recipe keys that differ: {}\n",
            c.recipe_differences.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "Percentages with 95 % bootstrap intervals; \"disjoint\" marks intervals that do not overlap.\n\n\
         | sweep | bin | variant | metric | A | n A | B | n B | B − A | disjoint |\n\
         |---|---|---|---|---|---:|---|---:|---:|---|"
    );
    for r in &c.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:+.1} | {} |",
            r.sweep,
            r.bin,
            r.variant,
            r.metric,
            fmt_interval(&r.a),
            r.a.n,
            fmt_interval(&r.b),
            r.b.n,
            r.diff,
            if r.disjoint { "yes" } else { "" }
        );
    }
    s
}

/// Writes `compare.md` and `compare.json` into `dir` and returns the markdown.
pub fn write_comparison(c: &Comparison, dir: &Path) -> anyhow::Result<String> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let md = render_comparison(c);
    let p = dir.join("compare.md");
    bico_dataset::io::write_atomic(&p, md.as_bytes())
        .with_context(|| format!("writing {}", p.display()))?;
    let p = dir.join("compare.json");
    bico_dataset::io::write_atomic(&p, serde_json::to_string_pretty(c)?.as_bytes())
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(md)
}
