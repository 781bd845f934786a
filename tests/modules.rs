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
            if let Some(group) = after.strip_prefix("::{") {
                // `crate::render::{tc::X, basic}`: each item's head is a child.
                let inner = &group[..group.find('}').unwrap_or(group.len())];
                let children: Vec<&str> = inner
                    .split(',')
                    .map(|item| ident_at(item.trim_start()))
                    .filter(|c| c.chars().next().is_some_and(|c| c.is_ascii_lowercase()))
                    .filter(|c| *c != "self")
                    .collect();
                if children.is_empty() {
                    out.insert(first.to_string());
                }
                for child in children {
                    out.insert(format!("{first}::{child}"));
                }
                continue;
            }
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

/// `super::` and `self::` paths written as `crate::` paths. In
/// `render/tc.rs` (module `render::tc`) `super::basic` is
/// `crate::render::basic`; in `render/mod.rs` (module `render`)
/// `super::error` is `crate::error`.
fn absolute_paths(text: &str, module: &str) -> String {
    let parts: Vec<&str> = module.split("::").collect();
    let parent = parts[..parts.len() - 1].join("::");
    let prefix = |m: &str| {
        if m.is_empty() {
            "crate::".to_string()
        } else {
            format!("crate::{m}::")
        }
    };
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find('s') {
        let (before, from) = rest.split_at(at);
        out.push_str(before);
        let boundary = out.chars().last().map_or(true, |c| {
            !(c.is_ascii_alphanumeric() || c == '_' || c == ':')
        });
        if boundary && from.starts_with("super::") {
            out.push_str(&prefix(&parent));
            rest = &from["super::".len()..];
        } else if boundary && from.starts_with("self::") {
            out.push_str(&prefix(module));
            rest = &from["self::".len()..];
        } else {
            out.push('s');
            rest = &from[1..];
        }
    }
    out.push_str(rest);
    out
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// Every import of a module from a higher layer.
fn violations(graph: &Graph) -> Vec<String> {
    let mut wrong = Vec::new();
    for (module, deps) in graph {
        for dep in deps {
            if layer_rank(dep) > layer_rank(module) {
                wrong.push(format!("{module} uses {dep}"));
            }
        }
    }
    wrong
}

/// A cycle of imports, if any (edges between a module and its own
/// descendants left out: a parent re-exports and dispatches to its children).
fn find_cycle(graph: &Graph) -> Option<Vec<String>> {
    fn related(a: &str, b: &str) -> bool {
        a.starts_with(&format!("{b}::")) || b.starts_with(&format!("{a}::"))
    }
    fn visit<'a>(
        node: &'a str,
        graph: &'a Graph,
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
                    if let Some(c) = visit(dep, graph, state, path) {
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
            if let Some(c) = visit(node, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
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
        let text = if module == "main" {
            text
        } else {
            absolute_paths(&text, &module)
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
    let wrong = violations(&graph);
    assert!(
        wrong.is_empty(),
        "imports against the layers {LAYERS:?}: {wrong:#?}"
    );
}

#[test]
fn modules_import_each_other_without_a_cycle() {
    if let Some(cycle) = find_cycle(&module_graph()) {
        panic!("import cycle: {}", cycle.join(" -> "));
    }
}

#[test]
fn the_checks_report_an_upward_import_and_a_cycle() {
    let graph = |edges: &[(&str, &str)]| {
        let mut g = Graph::new();
        for (a, b) in edges {
            g.entry(a.to_string()).or_default().insert(b.to_string());
            g.entry(b.to_string()).or_default();
        }
        g
    };
    let set = |names: &[&str]| {
        names
            .iter()
            .map(|s| s.to_string())
            .collect::<BTreeSet<String>>()
    };
    assert_eq!(
        violations(&graph(&[("data::particles", "app::bench")])).len(),
        1
    );
    assert!(violations(&graph(&[("app::bench", "data::particles")])).is_empty());
    let cycle = find_cycle(&graph(&[
        ("render::tc", "render::grid"),
        ("render::grid", "render::tc"),
    ]));
    assert!(cycle.is_some_and(|c| c.len() == 3), "a two-module cycle");
    assert!(find_cycle(&graph(&[
        ("render", "render::tc"),
        ("render::tc", "render")
    ]))
    .is_none());
    let text = "use super::basic::FrameTarget;\nuse self::model::Ray;\nlet s = assume::x;";
    let found = imports(&absolute_paths(text, "render::tc"), "crate");
    assert_eq!(
        found,
        set(&["render::basic", "render::tc"]),
        "super:: and self:: resolved"
    );
    let nested = imports("use crate::render::{tc::TcTarget, basic};", "crate");
    assert_eq!(
        nested,
        set(&["render::tc", "render::basic"]),
        "nested groups name each child"
    );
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
