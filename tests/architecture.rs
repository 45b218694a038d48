//! The workspace's architecture, checked on its sources:
//! - the engine's stage folders come in the method's order (Herda et al. 2000, Figure 1(b)) and a
//!   stage uses only the stages above it;
//! - no source file of any crate (engine, simulator, application) imports, directly or through
//!   other files, from a file that imports from it.
//!
//! The crate boundaries themselves (the engine knows nothing of the GUI or the simulator) are the
//! compiler's: `crates/engine/Cargo.toml` depends on neither. An edge is a path in code (`use`
//! trees and inline `crate::`/`super::`/`self::` paths, and paths through a child module that the
//! file declares); comments and `#[cfg(test)]` code are left out, since test code may reach
//! anywhere in its crate. A method called through `self` in an `impl` block of another file is
//! not a path and is not seen.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The engine's stages, in the paper's order; a stage may use itself and those before it.
const ENGINE_LAYERS: [&str; 9] = ["geometry", "io", "stereo", "tracking", "skeleton", "calibration", "capture", "edit", "export"];

/// The module path of each source file under `src` (`io/take.rs` → `io::take`, `io/mod.rs` → `io`,
/// `lib.rs` → the crate root), with its code stripped of comments and tests.
fn modules(src: &Path) -> BTreeMap<Vec<String>, String> {
    fn walk(dir: &Path, src: &Path, out: &mut BTreeMap<Vec<String>, String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, src, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).unwrap();
                let mut module: Vec<String> = rel.iter().map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string()).collect();
                if matches!(module.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    module.pop();
                }
                out.insert(module, code_of(&std::fs::read_to_string(&path).unwrap()));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, src, &mut out);
    out.remove(&Vec::new()); // the crate root only declares the modules
    out
}

/// The code of a source file without comments and without its `#[cfg(test)]` items (which by
/// convention close a file).
fn code_of(text: &str) -> String {
    let mut code = String::new();
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("#[cfg(test)]") {
            break;
        }
        if trimmed.starts_with("//") {
            continue;
        }
        let line = match line.find(" //") {
            Some(k) => &line[..k],
            None => line,
        };
        code.push_str(line);
        code.push('\n');
    }
    code
}

/// The child modules a file declares (`mod x;` / `pub mod x;`).
fn declared_children(code: &str) -> Vec<String> {
    code.lines()
        .filter_map(|l| {
            let l = l.trim();
            let l = l.strip_prefix("pub(crate) ").or_else(|| l.strip_prefix("pub ")).unwrap_or(l);
            l.strip_prefix("mod ").and_then(|r| r.strip_suffix(';')).map(|n| n.trim().to_string())
        })
        .collect()
}

/// Expand a `use` tree (`a::{b, c::{d, e}}`) into its paths.
fn expand_use_tree(tree: &str, prefix: &str, out: &mut Vec<String>) {
    let tree = tree.trim();
    if let Some(open) = tree.find('{') {
        let head = tree[..open].trim_end_matches("::");
        let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
        let prefix = join(prefix, head);
        let (mut depth, mut start) = (0, 0);
        for (i, ch) in inner.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    expand_use_tree(&inner[start..i], &prefix, out);
                    start = i + 1;
                }
                _ => {}
            }
        }
        expand_use_tree(&inner[start..], &prefix, out);
    } else if !tree.is_empty() {
        let name = tree.split(" as ").next().unwrap().trim();
        out.push(if name == "self" { prefix.to_string() } else { join(prefix, name) });
    }
}

fn join(prefix: &str, rest: &str) -> String {
    match (prefix.is_empty(), rest.is_empty()) {
        (true, _) => rest.to_string(),
        (_, true) => prefix.to_string(),
        _ => format!("{prefix}::{rest}"),
    }
}

/// Every path a file's code names: `use` trees and inline `crate::`, `super::`, `self::` paths.
fn paths_in(code: &str, children: &[String]) -> Vec<String> {
    let mut paths = Vec::new();
    let mut rest = code;
    while let Some(k) = rest.find("use ") {
        let before = rest[..k].chars().last();
        let after = &rest[k + 4..];
        let end = after.find(';').unwrap_or(after.len());
        if before.is_none_or(|c| !(c.is_alphanumeric() || c == '_')) {
            expand_use_tree(&after[..end].replace(['\n', ' '], " "), "", &mut paths);
        }
        rest = &after[end.min(after.len())..];
    }
    let bytes = code.as_bytes();
    let starts: Vec<&str> = ["crate", "super", "self"].into_iter().chain(children.iter().map(String::as_str)).collect();
    for start in starts {
        let mut from = 0;
        while let Some(k) = code[from..].find(&format!("{start}::")) {
            let at = from + k;
            from = at + start.len() + 2;
            if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_' || bytes[at - 1] == b':') {
                continue;
            }
            let end = code[at..].find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).map_or(code.len(), |e| at + e);
            paths.push(code[at..end].trim_end_matches(':').to_string());
        }
    }
    paths
}

/// The file (module path) that `path`, written in `module`, refers to: the longest prefix of its
/// absolute form that is a file. None for paths outside the crate.
fn resolve(path: &str, module: &[String], children: &[String], files: &BTreeSet<Vec<String>>) -> Option<Vec<String>> {
    let mut parts: Vec<&str> = path.split("::").filter(|p| !p.is_empty()).collect();
    let mut absolute: Vec<String> = match parts.first().copied() {
        Some("crate") => {
            parts.remove(0);
            Vec::new()
        }
        Some("self") => {
            parts.remove(0);
            // In `x.rs` or `x/mod.rs`, `self` is module `x` itself.
            module.to_vec()
        }
        Some("super") => {
            let mut base = module.to_vec();
            while parts.first() == Some(&"super") {
                parts.remove(0);
                base.pop();
            }
            base
        }
        Some(first) if children.iter().any(|c| c == first) => module.to_vec(),
        _ => return None,
    };
    absolute.extend(parts.iter().filter(|p| **p != "*").map(|p| p.to_string()));
    (0..=absolute.len()).rev().map(|n| absolute[..n].to_vec()).find(|m| files.contains(m))
}

/// The import graph of a crate: file → files it names.
fn graph(src: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let modules = modules(src);
    let files: BTreeSet<Vec<String>> = modules.keys().cloned().collect();
    let mut edges = BTreeMap::new();
    for (module, code) in &modules {
        let children = declared_children(code);
        let targets: BTreeSet<Vec<String>> =
            paths_in(code, &children).iter().filter_map(|p| resolve(p, module, &children, &files)).filter(|t| t != module).collect();
        edges.insert(module.clone(), targets);
    }
    edges
}

/// One cycle of the graph, if there is any, as the files around it.
fn find_cycle(edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Option<Vec<String>> {
    fn visit(
        node: &Vec<String>,
        edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        state: &mut BTreeMap<Vec<String>, u8>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<String>> {
        state.insert(node.clone(), 1);
        stack.push(node.clone());
        for next in edges.get(node).into_iter().flatten() {
            match state.get(next).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|n| n == next).unwrap();
                    let mut cycle: Vec<String> = stack[from..].iter().map(|m| m.join("::")).collect();
                    cycle.push(next.join("::"));
                    return Some(cycle);
                }
                0 => {
                    if let Some(cycle) = visit(next, edges, state, stack) {
                        return Some(cycle);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(node.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in edges.keys() {
        if state.get(node).copied().unwrap_or(0) == 0 {
            if let Some(cycle) = visit(node, edges, &mut state, &mut Vec::new()) {
                return Some(cycle);
            }
        }
    }
    None
}

fn crate_src(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
fn no_source_file_imports_in_a_cycle() {
    for src in ["crates/engine/src", "crates/sim/src", "src"] {
        let edges = graph(&crate_src(src));
        assert!(edges.len() > 5, "{src}: too few modules found ({})", edges.len());
        if let Some(cycle) = find_cycle(&edges) {
            panic!("{src}: import cycle {}", cycle.join(" -> "));
        }
    }
}

#[test]
fn engine_stages_use_only_the_stages_before_them() {
    let edges = graph(&crate_src("crates/engine/src"));
    let layer = |m: &[String]| ENGINE_LAYERS.iter().position(|l| m.first().map(String::as_str) == Some(*l));
    let mut wrong = Vec::new();
    for (module, targets) in &edges {
        let Some(own) = layer(module) else { panic!("{}: not in a stage folder", module.join("::")) };
        for target in targets {
            let theirs = layer(target).unwrap_or_else(|| panic!("{}: not in a stage folder", target.join("::")));
            if theirs > own {
                wrong.push(format!("{} uses {}", module.join("::"), target.join("::")));
            }
        }
    }
    assert!(wrong.is_empty(), "a stage uses a later one: {wrong:#?}");
}

/// The checker itself, on a small tree that has a cycle and one that has none.
#[test]
fn the_cycle_check_finds_a_cycle_through_super_and_use_trees() {
    let dir = tempfile::tempdir().unwrap();
    let write = |rel: &str, text: &str| {
        let path = dir.path().join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    };
    write("lib.rs", "pub mod a;\npub mod b;\n");
    write("a/mod.rs", "pub mod inner;\nuse crate::b::{self, B};\n// use crate::nothing;\n");
    write("a/inner.rs", "pub fn f() { super::super::b::g(); }\n");
    write("b.rs", "pub struct B;\npub fn g() {}\n#[cfg(test)]\nmod tests { use crate::a::inner; }\n");
    assert_eq!(find_cycle(&graph(dir.path())), None, "test code and comments are not edges");
    write("b.rs", "pub struct B;\npub fn g() { crate::a::inner::f(); }\n");
    let cycle = find_cycle(&graph(dir.path())).expect("a/inner -> b -> a/inner");
    assert!(cycle.contains(&"b".to_string()) && cycle.contains(&"a::inner".to_string()), "{cycle:?}");
}
