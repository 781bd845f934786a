//! `src/` reads as layers: every `crate::` path in a module names its own
//! layer or one below it, and the modules import each other without a cycle
//! (a parent and its own child modules excepted).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first. `main` is the binary, above everything.
const LAYERS: &[&str] = &[
    "error", "gpu", "data", "octree", "render", "embed", "sim", "app", "main",
];

/// Where the crate root's re-exports live.
const ROOT_REEXPORTS: &[(&str, &str)] = &[
    ("Error", "error"),
    ("Result", "error"),
    ("Context", "gpu"),
    ("Camera", "data::camera"),
    ("Interpolant", "data::field"),
    ("Kernel", "data::field"),
    ("ParticleSet", "data::particles"),
    ("TransferFunction", "data::transfer"),
    ("Image", "render"),
    ("Method", "render"),
    ("RenderSettings", "render"),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// `src/render/tc.rs` -> `render::tc`, `src/render/mod.rs` -> `render`.
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    if parts == ["lib"] {
        return String::new();
    }
    parts.join("::")
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The first two segments of every path after `crate::` (or `topocast::` in
/// the binary), with `{..}` groups flattened one level.
fn imports(text: &str, root: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let code: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let needle = format!("{root}::");
    let mut rest = code.as_str();
    while let Some(at) = rest.find(&needle) {
        let before = rest[..at].chars().last();
        rest = &rest[at + needle.len()..];
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        let mut heads = Vec::new();
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 0usize;
            let mut item_start = true;
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    c if item_start && depth == 0 && !c.is_whitespace() => {
                        heads.push(&group[i..]);
                        item_start = false;
                    }
                    _ => {}
                }
            }
        } else {
            heads.push(rest);
        }
        for head in heads {
            let first = ident_at(head);
            if first.is_empty() || first == "self" {
                continue;
            }
            if let Some((_, home)) = ROOT_REEXPORTS.iter().find(|(name, _)| *name == first) {
                out.insert(home.to_string());
                continue;
            }
            let after = &head[first.len()..];
            let second = after.strip_prefix("::").map(ident_at).unwrap_or("");
            if !second.is_empty()
                && second
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_ascii_lowercase())
            {
                out.insert(format!("{first}::{second}"));
            } else {
                out.insert(first.to_string());
            }
        }
    }
    out
}

fn layer_rank(module: &str) -> usize {
    let top = module.split("::").next().unwrap_or("");
    LAYERS
        .iter()
        .position(|l| *l == top)
        .unwrap_or_else(|| panic!("module {module:?} is in no layer of {LAYERS:?}"))
}

fn module_graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut graph = BTreeMap::new();
    for file in files {
        let module = module_of(&src, &file);
        if module.is_empty() {
            continue; // lib.rs declares the layers and re-exports
        }
        let text = std::fs::read_to_string(&file).unwrap();
        let root = if module == "main" {
            "topocast"
        } else {
            "crate"
        };
        graph.insert(module, imports(&text, root));
    }
    // A path may name an item of a module rather than a child module
    // (`crate::render::Image`): cut it back to the longest known module.
    let known: BTreeSet<String> = graph.keys().cloned().collect();
    for deps in graph.values_mut() {
        *deps = deps
            .iter()
            .map(|d| {
                if known.contains(d) {
                    d.clone()
                } else {
                    d.split("::").next().unwrap().to_string()
                }
            })
            .collect();
    }
    graph
}

#[test]
fn every_module_imports_only_its_layer_or_lower_ones() {
    let graph = module_graph();
    assert!(graph.contains_key("render::tc") && graph.contains_key("data::particles"));
    let mut wrong = Vec::new();
    for (module, deps) in &graph {
        for dep in deps {
            if layer_rank(dep) > layer_rank(module) {
                wrong.push(format!("{module} uses {dep}"));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports against the layers {LAYERS:?}: {wrong:#?}"
    );
}

#[test]
fn modules_import_each_other_without_a_cycle() {
    let graph = module_graph();
    let related =
        |a: &str, b: &str| a.starts_with(&format!("{b}::")) || b.starts_with(&format!("{a}::"));
    // Depth-first search for a back edge, parent-child edges left out.
    fn visit<'a>(
        node: &'a str,
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        related: &dyn Fn(&str, &str) -> bool,
        state: &mut BTreeMap<&'a str, u8>,
        path: &mut Vec<&'a str>,
    ) -> Option<Vec<String>> {
        state.insert(node, 1);
        path.push(node);
        for dep in graph.get(node).into_iter().flatten() {
            if dep == node || related(node, dep) || !graph.contains_key(dep) {
                continue;
            }
            match state.get(dep.as_str()) {
                Some(1) => {
                    let from = path.iter().position(|n| n == dep).unwrap();
                    let mut cycle: Vec<String> =
                        path[from..].iter().map(|s| s.to_string()).collect();
                    cycle.push(dep.clone());
                    return Some(cycle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(dep, graph, related, state, path) {
                        return Some(c);
                    }
                }
            }
        }
        path.pop();
        state.insert(node, 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if !state.contains_key(node.as_str()) {
            let mut path = Vec::new();
            if let Some(cycle) = visit(node, &graph, &related, &mut state, &mut path) {
                panic!("import cycle: {}", cycle.join(" -> "));
            }
        }
    }
}

#[test]
fn the_import_scanner_sees_grouped_and_plain_paths() {
    let text = "use crate::{error::Result, gpu::{Buffer, Context}, Image};\n// crate::app::bench\nlet x = crate::data::npy::write_f32;";
    let found = imports(text, "crate");
    let expect: BTreeSet<String> = ["error", "gpu", "render", "data::npy"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(
        found, expect,
        "items are cut to their module, comments are not imports"
    );
}
