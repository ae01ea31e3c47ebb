//! The crate's layers, enforced: every `crate::…` (and `super::…`) path in `src/` is
//! resolved to the module it names, and a module may only name modules of its own layer or
//! a lower one.
//!
//! | rank | layer | what |
//! |---|---|---|
//! | 0 | core | no wgpu: parameter/result types shared by the GPU kernels and their CPU twins ([`params`]), the CPU twins, geometry, the Kalman core, images, atomic file writes, the raster canvas, and the estimators (MHT/GNN/JCBB, the EKF map, the VISTA tracker, partition, max-flow, MATRIX) |
//! | 1 | gpu | `src/gpu`: the context, one host module per kernel |
//! | 2 | pipeline | `src/pipeline`, and the stages that choose GPU or CPU on an `Exec` (`frontend`, `stereo::disparity`, `vista::fovea`, `vista::segment`) |
//! | 3 | app | the CLI, the Python binding, `app` (the pipelines' file I/O and plots), `vigil bench`, robot-log formats (`mcap`), the simulators |
//!
//! The map is [`LAYERS`] below (longest prefix wins; every module in `src/` must be in it,
//! so a new module has to be placed). `#[cfg(test)]` modules are not scanned: a unit test
//! may compare a CPU twin against its GPU kernel. [`EXCEPTIONS`] lists the edges still
//! allowed, each with its reason; the test also fails when an exception is no longer
//! needed, so the list can only shrink.
//!
//! The same test checks that the app-layer dependencies (clap, indicatif, anyhow) are
//! optional and enabled only by the `cli` feature.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const CORE: u8 = 0;
const GPU: u8 = 1;
const PIPELINE: u8 = 2;
const APP: u8 = 3;

/// Module path prefix → layer. Longest prefix wins.
const LAYERS: &[(&str, u8)] = &[
    // core
    ("error", CORE),
    ("image", CORE),
    ("output", CORE), // atomic writes and output plans: the image codecs use them
    ("draw", CORE),   // the raster canvas: depends on `image` only
    ("chart", CORE),  // plotters figures: depends on `draw` and `error` only
    ("params", CORE),
    ("geometry", CORE),
    ("kalman", CORE),
    ("cpu", CORE),
    ("slam", CORE),
    ("track", CORE),
    ("sonar", CORE),
    ("stereo", CORE),
    ("vista", CORE),
    ("matrix", CORE),
    // gpu
    ("gpu", GPU),
    // pipeline
    ("pipeline", PIPELINE),
    ("frontend", PIPELINE),
    ("stereo::disparity", PIPELINE),
    ("vista::fovea", PIPELINE),
    ("vista::segment", PIPELINE),
    // app
    ("lib", APP), // the crate root re-exports from every layer
    ("app", APP), // the pipelines' batch I/O: output files, CSV, plots, simulator glue
    ("main", APP),
    ("cli", APP),
    ("python", APP),
    ("bench", APP),
    ("stereo::bench", APP),
    ("mcap", APP),
    ("sonar::sim", APP),
    ("sonar::segment", APP), // the `vigil sonar segment` folder tool: CSV and overlays
    ("vista::sim", APP),
    ("matrix::sim", APP),
    ("matrix::vista_source", APP), // the closed loop: renders scenes and runs VISTA
    ("track::scenario", APP),
    ("track::landmark_sim", APP),
];

/// `(from, to, why)`: edges from a lower to a higher layer still allowed. Must shrink.
const EXCEPTIONS: &[(&str, &str, &str)] = &[];

fn layer_of(module: &str) -> Option<(&'static str, u8)> {
    LAYERS
        .iter()
        .filter(|(p, _)| module == *p || module.starts_with(&format!("{p}::")))
        .max_by_key(|(p, _)| p.len())
        .map(|(p, l)| (*p, *l))
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `src/a/b.rs` → `["a", "b"]`; `src/a/mod.rs` → `["a"]`.
fn module_of(file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src_dir()).unwrap().with_extension("");
    let mut m: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if m.last().is_some_and(|l| l == "mod") && m.len() > 1 {
        m.pop();
    }
    m
}

/// The source without comments, string/char literals and `#[cfg(test)]` items.
fn code_of(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let end = src[i + 2..].find("*/").map_or(b.len(), |e| i + 2 + e + 2);
            i = end;
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'r' && (b[i..].starts_with(b"r#\"") || b[i..].starts_with(b"r\"")) {
            let hashes = b[i + 1..].iter().take_while(|&&c| c == b'#').count();
            let close = format!("\"{}", "#".repeat(hashes));
            let start = i + 2 + hashes;
            i = src[start..]
                .find(&close)
                .map_or(b.len(), |e| start + e + close.len());
            out.push_str("\"\"");
        } else if b[i] == b'\'' && i + 2 < b.len() && (b[i + 2] == b'\'' || b[i + 1] == b'\\') {
            // a char literal ('x', '\n', '\''); a lifetime has no closing quote
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
        } else {
            let c = src[i..].chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    strip_cfg_test(&out)
}

/// Removes every item that follows a `#[cfg(test)]` attribute (to its closing brace or `;`).
fn strip_cfg_test(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let item = &rest[at..];
        let mut depth = 0i32;
        let mut end = item.len();
        for (k, c) in item.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = k + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = k + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Expands a use tree starting at `s` (just after `crate::` or `super::`): the paths it
/// names, each as a list of segments, appended to `prefix`.
fn paths_at(s: &str, prefix: Vec<String>, out: &mut Vec<Vec<String>>) -> usize {
    let s_trim = s.trim_start();
    let mut i = s.len() - s_trim.len();
    if s_trim.starts_with('{') {
        i += 1;
        loop {
            let rest = &s[i..];
            let t = rest.trim_start();
            i += rest.len() - t.len();
            if t.starts_with('}') {
                return i + 1;
            }
            if t.starts_with(',') {
                i += 1;
                continue;
            }
            if t.is_empty() {
                return i;
            }
            let used = paths_at(&s[i..], prefix.clone(), out);
            if used == 0 {
                return i;
            }
            i += used;
        }
    }
    let name: String = s[i..].chars().take_while(|&c| is_ident(c)).collect();
    if name.is_empty() {
        if !prefix.is_empty() {
            out.push(prefix);
        }
        return i;
    }
    i += name.len();
    let mut p = prefix;
    if name != "self" {
        p.push(name);
    }
    if s[i..].starts_with("::") {
        i + 2 + paths_at(&s[i + 2..], p, out)
    } else {
        out.push(p);
        i
    }
}

/// Every module path the code names through `crate::` or `super::`, resolved.
fn named_paths(module: &[String], code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        if at > 0 && is_ident(code[..at].chars().next_back().unwrap()) {
            continue;
        }
        paths_at(&code[at + 7..], Vec::new(), &mut out);
    }
    let mut at = 0;
    while let Some(k) = code[at..].find("super::") {
        let start = at + k;
        at = start + 7;
        if start > 0 && is_ident(code[..start].chars().next_back().unwrap()) {
            continue;
        }
        if code[..start].ends_with("super::") {
            continue; // counted from the first `super::` of the chain
        }
        let mut base: Vec<String> = module.to_vec();
        let mut j = start;
        while code[j..].starts_with("super::") {
            base.pop();
            j += 7;
        }
        paths_at(&code[j..], base, &mut out);
    }
    out
}

#[test]
fn no_lower_layer_names_a_higher_one() {
    let mut files = Vec::new();
    rust_files(&src_dir(), &mut files);
    assert!(
        files.len() > 50,
        "found only {} files under src/",
        files.len()
    );
    let mut unmapped = BTreeSet::new();
    let mut violations = Vec::new();
    let mut used_exceptions = BTreeSet::new();
    let mut edges = 0;
    for f in &files {
        let module = module_of(f);
        let from = module.join("::");
        let Some((_, from_layer)) = layer_of(&from) else {
            unmapped.insert(from);
            continue;
        };
        let code = code_of(&std::fs::read_to_string(f).unwrap());
        for p in named_paths(&module, &code) {
            let to = p.join("::");
            let Some((_, to_layer)) = layer_of(&to) else {
                continue; // an item of the crate root (a macro, a re-export) or a local
            };
            edges += 1;
            if to_layer <= from_layer {
                continue;
            }
            let within = |m: &str, p: &str| m == p || m.starts_with(&format!("{p}::"));
            let exc = EXCEPTIONS
                .iter()
                .position(|(a, b, _)| within(&from, a) && within(&to, b));
            match exc {
                Some(k) => {
                    used_exceptions.insert(k);
                }
                None => violations.push(format!(
                    "{} ({from}, layer {from_layer}) names crate::{to} (layer {to_layer})",
                    f.strip_prefix(src_dir()).unwrap().display()
                )),
            }
        }
    }
    assert!(
        edges > 300,
        "only {edges} crate paths found: is the scanner broken?"
    );
    assert!(
        unmapped.is_empty(),
        "modules missing from LAYERS: {unmapped:?}"
    );
    violations.sort();
    violations.dedup();
    assert!(
        violations.is_empty(),
        "{} layering violations:\n{}",
        violations.len(),
        violations.join("\n")
    );
    let stale: Vec<_> = (0..EXCEPTIONS.len())
        .filter(|k| !used_exceptions.contains(k))
        .map(|k| format!("{} -> {}", EXCEPTIONS[k].0, EXCEPTIONS[k].1))
        .collect();
    assert!(
        stale.is_empty(),
        "exceptions no longer needed (remove them): {stale:?}"
    );
}

#[test]
fn scanner_resolves_use_trees_and_super() {
    let module: Vec<String> = vec!["vista".into(), "tracker".into()];
    let code = code_of(
        "use crate::gpu::{kernels::sad::{A, B}, Exec};\n\
         use super::super::pipeline::vista as v;\n\
         // use crate::cli::X;\n\
         let s = \"crate::bench::Y\";\n\
         fn f<'a>(x: &'a str) -> char { '{' }\n\
         use super::obstacles::*;\n\
         #[cfg(test)]\nmod tests { use crate::bench::Z; }\n",
    );
    let got: Vec<String> = named_paths(&module, &code)
        .iter()
        .map(|p| p.join("::"))
        .collect();
    assert_eq!(
        got,
        [
            "gpu::kernels::sad::A",
            "gpu::kernels::sad::B",
            "gpu::Exec",
            "pipeline::vista",
            "vista::obstacles"
        ]
    );
    assert_eq!(
        layer_of("vista::fovea::Foveator").map(|l| l.1),
        Some(PIPELINE)
    );
    assert_eq!(layer_of("vista::tracker").map(|l| l.1), Some(CORE));
    assert_eq!(layer_of("stereo::bench").map(|l| l.1), Some(APP));
}

#[test]
fn app_dependencies_are_behind_the_cli_feature() {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    let doc: toml::Value = toml::from_str(&text).unwrap();
    let deps = doc["dependencies"].as_table().unwrap();
    let features = doc["features"].as_table().unwrap();
    let default: Vec<&str> = features["default"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(default.contains(&"cli"), "`cli` must be a default feature");
    for dep in ["clap", "indicatif", "anyhow"] {
        let d = &deps[dep];
        assert_eq!(
            d.get("optional").and_then(|v| v.as_bool()),
            Some(true),
            "[dependencies] {dep} must be optional = true"
        );
        let enabling: Vec<&String> = features
            .iter()
            .filter(|(_, list)| {
                list.as_array()
                    .unwrap()
                    .iter()
                    .any(|v| v.as_str() == Some(&format!("dep:{dep}")))
            })
            .map(|(name, _)| name)
            .collect();
        assert_eq!(enabling, ["cli"], "{dep} must be enabled by `cli` alone");
    }
    let bins = doc["bin"].as_array().unwrap();
    for b in bins {
        let req = b["required-features"].as_array().unwrap();
        assert!(req.iter().any(|v| v.as_str() == Some("cli")), "{b:?}");
    }
    let python: Vec<&str> = features["python"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        python.contains(&"cli"),
        "`python` drives the CLI: it must imply `cli`"
    );
}

/// `1.87.0` → `(1, 87, 0)`.
fn version_triple(v: &str) -> (u64, u64, u64) {
    let mut it = v.split('.').map(|p| p.parse::<u64>().unwrap_or(0));
    let mut n = || it.next().unwrap_or(0);
    (n(), n(), n())
}

/// `rust-version` in Cargo.toml is a promise: no crate the build resolves (normal, build
/// and dev dependencies for this host, through `Cargo.lock`) may declare a newer one. The
/// code itself is held to it by clippy's `incompatible_msrv` lint, which reads the same
/// field. The graph comes from `cargo metadata --offline` (the registry is local once the
/// crate has been built).
#[test]
fn declared_rust_version_covers_every_locked_dependency() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let host = std::process::Command::new(std::env::var("RUSTC").unwrap_or("rustc".into()))
        .arg("-vV")
        .output()
        .expect("rustc -vV");
    let host = String::from_utf8_lossy(&host.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_string))
        .expect("rustc -vV names the host");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline", "--locked"])
        .args(["--filter-platform", &host, "--manifest-path"])
        .arg(&manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let root = m["resolve"]["root"].as_str().unwrap().to_string();
    let packages: std::collections::HashMap<&str, &serde_json::Value> = m["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p))
        .collect();
    let ours = packages[root.as_str()]["rust_version"]
        .as_str()
        .expect("Cargo.toml declares rust-version");
    let nodes: std::collections::HashMap<&str, &serde_json::Value> = m["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| (n["id"].as_str().unwrap(), n))
        .collect();
    // walk the graph: dev edges only from the root
    let mut seen: BTreeSet<&str> = BTreeSet::new();
    let mut stack = vec![root.as_str()];
    while let Some(id) = stack.pop() {
        if !seen.insert(id) {
            continue;
        }
        for d in nodes[id]["deps"].as_array().unwrap() {
            let kinds = d["dep_kinds"].as_array().unwrap();
            let follow = kinds
                .iter()
                .any(|k| k["kind"].is_null() || k["kind"] == "build" || id == root);
            if follow {
                stack.push(d["pkg"].as_str().unwrap());
            }
        }
    }
    assert!(seen.len() > 50, "only {} crates resolved", seen.len());
    let newer: Vec<String> = seen
        .iter()
        .filter_map(|id| {
            let p = packages[id];
            let rv = p["rust_version"].as_str()?;
            (version_triple(rv) > version_triple(ours))
                .then(|| format!("{} {} needs {rv}", p["name"], p["version"]))
        })
        .collect();
    assert!(
        newer.is_empty(),
        "Cargo.toml says rust-version = {ours}, but: {newer:?}"
    );
}

/// Every public error enum is `#[non_exhaustive]` (issue 13: a new variant must not break
/// a caller's `match`). The attribute must sit among the enum's own attributes.
#[test]
fn public_error_enums_are_non_exhaustive() {
    let mut files = Vec::new();
    rust_files(&src_dir(), &mut files);
    let mut found = 0;
    let mut missing = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            let Some(rest) = l.strip_prefix("pub enum ") else {
                continue;
            };
            let name: String = rest.chars().take_while(|c| is_ident(*c)).collect();
            if !name.ends_with("Error") {
                continue;
            }
            found += 1;
            let attrs = lines[..i].iter().rev().take_while(|a| {
                a.trim_start().starts_with("#[") || a.trim_start().starts_with("///")
            });
            if !attrs.into_iter().any(|a| a.trim() == "#[non_exhaustive]") {
                missing.push(format!("{}: {name}", f.display()));
            }
        }
    }
    assert!(found >= 15, "only {found} public error enums found");
    assert!(missing.is_empty(), "not #[non_exhaustive]: {missing:?}");
}
