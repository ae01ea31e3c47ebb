//! Golden files for the CLI outputs of `vigil demo`: every CSV, JSON and PFM file the demo
//! writes from the bundled `assets/` is compared byte for byte with its copy under
//! `tests/golden/<step>/<file>`.
//!
//! * `cargo test --test golden` runs `vigil demo --out <tmp> --assets assets` once and
//!   compares; a mismatch names the file and its first differing line.
//! * `VIGIL_UPDATE_GOLDEN=1 cargo test --test golden` rewrites `tests/golden/` from the
//!   run (and removes golden files the demo no longer writes). Do this after a deliberate
//!   change of an algorithm or a format, and review the diff.
//!
//! Masked before the comparison (and stored masked), because they are not functions of
//! the inputs:
//! * wall-clock columns and keys — see [`is_wall_clock`]: CSV columns and JSON keys whose
//!   name starts with `ms_` / `t_ms` or ends in `_ms` / `_ms_max` (stage timings, latency),
//!   written as `*`;
//! * the absolute output and repository paths, written as `$OUT` and `$ROOT`.
//!
//! PNG files are not compared (the plots are checked by the pipelines' own tests); PFM
//! files are compared raw.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn golden_dir() -> PathBuf {
    root().join("tests").join("golden")
}

/// Column or key names that hold wall-clock time (masked).
fn is_wall_clock(name: &str) -> bool {
    let n = name.trim().trim_matches('"').to_ascii_lowercase();
    n.starts_with("ms_")
        || n.starts_with("t_ms")
        || n.ends_with("_ms")
        || n.ends_with("_ms_max")
        || n.ends_with("_ms_mean")
        || n.contains("latency")
        || n == "ms"
}

/// Files under `dir` (relative paths, sorted) with a compared extension.
fn compared_files(dir: &Path) -> Vec<PathBuf> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(d) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, out);
            } else if matches!(
                p.extension().and_then(|x| x.to_str()),
                Some("csv" | "json" | "pfm")
            ) {
                out.push(p.strip_prefix(base).unwrap().to_path_buf());
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

/// CSV with its wall-clock columns replaced by `*` (header kept).
fn mask_csv(text: &str) -> String {
    let mut lines = text.split_inclusive('\n');
    let Some(header) = lines.next() else {
        return String::new();
    };
    let masked: Vec<usize> = header
        .trim_end_matches(['\n', '\r'])
        .split(',')
        .enumerate()
        .filter(|(_, h)| is_wall_clock(h))
        .map(|(i, _)| i)
        .collect();
    let mut s = String::from(header);
    for l in lines {
        if masked.is_empty() {
            s.push_str(l);
            continue;
        }
        let end = &l[l.trim_end_matches(['\n', '\r']).len()..];
        let body = &l[..l.len() - end.len()];
        let f: Vec<&str> = body
            .split(',')
            .enumerate()
            .map(|(i, v)| {
                if masked.contains(&i) && !v.is_empty() {
                    "*"
                } else {
                    v
                }
            })
            .collect();
        s.push_str(&f.join(","));
        s.push_str(end);
    }
    s
}

/// JSON text with the values of wall-clock keys replaced by `"*"` (line-based: the
/// writers emit one `"key": value` per line, as `serde_json::to_string_pretty` does).
fn mask_json(text: &str) -> String {
    let mut s = String::new();
    for l in text.split_inclusive('\n') {
        let t = l.trim_start();
        if let Some(rest) = t.strip_prefix('"') {
            if let Some(q) = rest.find("\":") {
                let key = &rest[..q];
                let v = rest[q + 2..].trim();
                let scalar = !v.starts_with('{') && !v.starts_with('[');
                if is_wall_clock(key) && scalar {
                    let indent = &l[..l.len() - t.len()];
                    let comma = if v.trim_end().ends_with(',') { "," } else { "" };
                    let nl = if l.ends_with('\n') { "\n" } else { "" };
                    s.push_str(&format!("{indent}\"{key}\": \"*\"{comma}{nl}"));
                    continue;
                }
            }
        }
        s.push_str(l);
    }
    s
}

/// The bytes compared for one output file.
fn normalise(rel: &Path, bytes: Vec<u8>, out: &Path) -> Vec<u8> {
    let ext = rel.extension().and_then(|x| x.to_str()).unwrap_or("");
    if ext == "pfm" {
        return bytes;
    }
    let text = String::from_utf8(bytes).unwrap_or_else(|e| panic!("{}: {e}", rel.display()));
    let text = text
        .replace(&out.display().to_string(), "$OUT")
        .replace(&root().display().to_string(), "$ROOT");
    match ext {
        "csv" => mask_csv(&text),
        "json" => mask_json(&text),
        _ => text,
    }
    .into_bytes()
}

/// First differing line of two texts (or the first differing byte offset).
fn first_difference(want: &[u8], got: &[u8]) -> String {
    if let (Ok(a), Ok(b)) = (std::str::from_utf8(want), std::str::from_utf8(got)) {
        for (i, (x, y)) in a.lines().zip(b.lines()).enumerate() {
            if x != y {
                return format!("line {}:\n  golden: {x}\n  now:    {y}", i + 1);
            }
        }
        return format!(
            "{} lines in the golden file, {} now",
            a.lines().count(),
            b.lines().count()
        );
    }
    let k = want.iter().zip(got).position(|(a, b)| a != b);
    format!(
        "{} bytes in the golden file, {} now; first difference at byte {:?}",
        want.len(),
        got.len(),
        k
    )
}

fn run_demo(out: &Path) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .arg("demo")
        .arg("--out")
        .arg(out)
        .arg("--assets")
        .arg(root().join("assets"))
        .output()
        .expect("run vigil demo");
    assert!(
        o.status.success(),
        "vigil demo failed ({}):\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn demo_outputs_match_golden_files() {
    let out = std::env::temp_dir().join(format!("vigil-golden-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    run_demo(&out);
    let now: BTreeMap<PathBuf, Vec<u8>> = compared_files(&out)
        .into_iter()
        .map(|rel| {
            let b = std::fs::read(out.join(&rel)).unwrap();
            let n = normalise(&rel, b, &out);
            (rel, n)
        })
        .collect();
    assert!(
        now.len() >= 5,
        "the demo wrote only {} CSV/JSON/PFM files",
        now.len()
    );
    let gdir = golden_dir();
    let update = std::env::var("VIGIL_UPDATE_GOLDEN").is_ok_and(|v| v == "1");
    if update {
        for rel in compared_files(&gdir) {
            if !now.contains_key(&rel) {
                std::fs::remove_file(gdir.join(&rel)).unwrap();
            }
        }
        for (rel, b) in &now {
            let p = gdir.join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, b).unwrap();
        }
        eprintln!("rewrote {} golden files in {}", now.len(), gdir.display());
    }
    let mut problems = Vec::new();
    for rel in compared_files(&gdir) {
        if !now.contains_key(&rel) {
            problems.push(format!(
                "{}: golden file, not written by the demo",
                rel.display()
            ));
        }
    }
    for (rel, got) in &now {
        match std::fs::read(gdir.join(rel)) {
            Err(_) => problems.push(format!(
                "{}: written by the demo, no golden file (VIGIL_UPDATE_GOLDEN=1 adds it)",
                rel.display()
            )),
            Ok(want) if &want != got => problems.push(format!(
                "{}: differs from its golden file, {}",
                rel.display(),
                first_difference(&want, got)
            )),
            Ok(_) => {}
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    assert!(
        problems.is_empty(),
        "{} golden mismatch(es) (VIGIL_UPDATE_GOLDEN=1 cargo test --test golden rewrites \
         tests/golden/ after a deliberate change):\n{}",
        problems.len(),
        problems.join("\n")
    );
}

#[test]
fn masking_hides_only_wall_clock_fields() {
    let csv = "frame,x,ms_total,t_ms\n0,1.5,3.25,4\n1,2.5,,7\n";
    assert_eq!(
        mask_csv(csv),
        "frame,x,ms_total,t_ms\n0,1.5,*,*\n1,2.5,,*\n"
    );
    let json = "{\n  \"x\": 1.5,\n  \"render_ms\": 12.3,\n  \"n\": 2\n}";
    assert_eq!(
        mask_json(json),
        "{\n  \"x\": 1.5,\n  \"render_ms\": \"*\",\n  \"n\": 2\n}"
    );
    assert!(!is_wall_clock("time") && !is_wall_clock("sigma_x"));
}
