//! The estimator's modules follow its data path with no import cycle (the crate doc lists the
//! order): every `crate::<module>` path in a top-level module's non-test code must name a module
//! earlier in the order. Test modules (`#[cfg(test)] mod tests { .. }` and `tests.rs` files) may
//! reach anything.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The data path, upstream first. A module may use only modules before it.
const ORDER: [&str; 9] = [
    "error", "geometry", "sample", "solver", "baseline", "net", "run", "infer", "train",
];

/// The text of `src` without its `#[cfg(test)] mod tests { .. }` blocks and comment lines.
fn non_test_code(src: &str) -> String {
    let mut text = src.to_string();
    while let Some(at) = text.find("#[cfg(test)]") {
        let rest = &text[at..];
        let Some(open) = rest.find('{') else { break };
        let head = &rest[..open];
        if !head.contains("mod tests") {
            // Another cfg(test) item: drop just the attribute.
            text.replace_range(at..at + "#[cfg(test)]".len(), "");
            continue;
        }
        let mut depth = 0usize;
        let mut end = rest.len();
        for (i, c) in rest[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        text.replace_range(at..at + end, "");
    }
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn crate_paths(code: &str) -> BTreeSet<String> {
    code.match_indices("crate::")
        .map(|(i, m)| {
            code[i + m.len()..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect::<String>()
        })
        .collect()
}

fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn modules_import_only_upstream_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    walk(&src, &mut files);
    let mut uses: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        if f.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if top == "lib" {
            continue;
        }
        let code = non_test_code(&std::fs::read_to_string(f).unwrap());
        let entry = uses.entry(top.clone()).or_default();
        for m in crate_paths(&code) {
            if m != top && ORDER.contains(&m.as_str()) {
                entry.insert(m);
            }
        }
    }
    let rank = |m: &str| ORDER.iter().position(|o| *o == m);
    let mut wrong = Vec::new();
    for (m, deps) in &uses {
        let Some(r) = rank(m) else {
            wrong.push(format!("module `{m}` is not in the data-path order"));
            continue;
        };
        for d in deps {
            if rank(d).is_some_and(|rd| rd > r) {
                wrong.push(format!("`{m}` uses `{d}`, which comes after it"));
            }
        }
    }
    assert!(
        uses.len() >= 8,
        "only {} modules found under {}",
        uses.len(),
        src.display()
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn the_check_sees_a_downstream_use() {
    let code = non_test_code(
        "use crate::geometry::Knn;\n// crate::train in a comment\nfn f() { crate::infer::x(); }\n\
         #[cfg(test)]\nmod tests { use crate::train::step; }\n",
    );
    let paths = crate_paths(&code);
    assert!(paths.contains("geometry") && paths.contains("infer"));
    assert!(!paths.contains("train"), "{paths:?}");
}
