//! No module cycle inside `host-tools` or `coordinet-convert` (issue 11): the `use` graph of each
//! crate's `src/`, read as text, is acyclic.
//!
//! A module is a file (`a/b.rs` or `a/b/mod.rs` is `a::b`). Module `A` depends on `B` when a file
//! of `A` names `crate::B…` or `super::…B…` (comments and strings in the path are not parsed, so a
//! path in a doc comment does not count; a path in code always does). Both ends are cut to their
//! first two segments (`cmd::export`, `io::tum`). A parent depends on its children (it declares
//! them, and may dispatch to them: `cmd` → `cmd::export`), so a child naming anything that leads
//! back to its parent is a cycle; a child naming its own ancestor directly (`io::tum` using
//! `io::FileError`) is containment and not counted. The test prints the edges it found.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

/// Every `.rs` file under `src` with its module path.
fn modules(src: &Path) -> BTreeMap<Module, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).unwrap().with_extension("");
                let mut m: Module = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
                if m.last().is_some_and(|l| l == "mod" || l == "lib" || l == "main") {
                    m.pop();
                }
                out.insert(m, path);
            }
        }
    }
    out
}

/// The code of a file without its comments.
fn code(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("//") {
            rest = r.find('\n').map_or("", |i| &r[i..]);
        } else if let Some(r) = rest.strip_prefix("/*") {
            rest = r.find("*/").map_or("", |i| &r[i + 2..]);
        } else {
            let c = rest.chars().next().unwrap();
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

/// The paths a file names from `crate::` or `super::`, as module-relative segment lists (a group
/// `crate::{a::x, b}` gives `a::x` and `b`).
fn named_paths(module: &Module, code: &str) -> Vec<Module> {
    let mut out = Vec::new();
    let word = |c: char| c.is_alphanumeric() || c == '_';
    for (start, root) in code
        .match_indices("crate::")
        .map(|(i, _)| (i, "crate"))
        .chain(code.match_indices("super::").map(|(i, _)| (i, "super")))
    {
        if start > 0 && code[..start].ends_with(|c: char| word(c) || c == ':') {
            continue; // `$crate::`, `foo_crate::`, or the second `super::` of `super::super::`
        }
        let tail = &code[start + root.len() + 2..];
        let mut base: Module =
            if root == "crate" { Vec::new() } else { module[..module.len().saturating_sub(1)].to_vec() };
        let mut rest = tail;
        while let Some(r) = rest.strip_prefix("super::") {
            base.pop();
            rest = r;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let segments: Vec<String> =
                    item.trim().split("::").map(|s| s.chars().take_while(|&c| word(c)).collect()).collect();
                let segments: Vec<String> = segments.into_iter().take_while(|s| !s.is_empty()).take(2).collect();
                if !segments.is_empty() {
                    let mut p = base.clone();
                    p.extend(segments);
                    out.push(p);
                }
            }
        } else {
            let mut p = base;
            for seg in rest.split("::") {
                let s: String = seg.chars().take_while(|&c| word(c)).collect();
                if s.is_empty() {
                    break;
                }
                p.push(s.clone());
                if s.len() != seg.len() {
                    break;
                }
            }
            out.push(p);
        }
    }
    out
}

/// The dependency edges between modules (cut to two segments) of the crate in `src`.
fn edges(src: &Path) -> BTreeSet<(Module, Module)> {
    let mods = modules(src);
    let cut = |m: &[String]| m[..m.len().min(2)].to_vec();
    let mut out = BTreeSet::new();
    for m in mods.keys().filter(|m| m.len() == 2) {
        out.insert((m[..1].to_vec(), m.clone()));
    }
    for (m, path) in &mods {
        let text = code(&std::fs::read_to_string(path).unwrap());
        for p in named_paths(m, &text) {
            let target = (1..=p.len()).rev().map(|i| p[..i].to_vec()).find(|q| mods.contains_key(q));
            let Some(target) = target else { continue };
            let (a, b) = (cut(m), cut(&target));
            if b.is_empty() || a.starts_with(&b) || b.starts_with(&a) {
                continue;
            }
            out.insert((a, b));
        }
    }
    out
}

/// A cycle of the graph, if it has one.
fn find_cycle(edges: &BTreeSet<(Module, Module)>) -> Option<Vec<Module>> {
    let mut next: BTreeMap<&Module, Vec<&Module>> = BTreeMap::new();
    for (a, b) in edges {
        next.entry(a).or_default().push(b);
    }
    // 0 unvisited, 1 on the stack, 2 done.
    fn visit<'a>(
        m: &'a Module,
        next: &BTreeMap<&'a Module, Vec<&'a Module>>,
        state: &mut BTreeMap<&'a Module, u8>,
        stack: &mut Vec<&'a Module>,
    ) -> Option<Vec<Module>> {
        state.insert(m, 1);
        stack.push(m);
        for &n in next.get(m).into_iter().flatten() {
            match state.get(n).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|s| *s == n).unwrap();
                    return Some(stack[from..].iter().map(|s| (*s).clone()).collect());
                }
                0 => {
                    if let Some(c) = visit(n, next, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(m, 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in next.keys() {
        if state.get(m).copied().unwrap_or(0) == 0
            && let Some(c) = visit(m, &next, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

fn name(m: &Module) -> String {
    if m.is_empty() { "crate".into() } else { m.join("::") }
}

#[test]
fn no_module_cycle_in_host_tools_or_convert() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for src in [root.join("src"), root.join("convert/src")] {
        let edges = edges(&src);
        println!("{}: {} edges", src.display(), edges.len());
        for (a, b) in &edges {
            println!("  {} -> {}", name(a), name(b));
        }
        assert!(edges.len() > 10, "{}: the parser found almost no edges", src.display());
        if let Some(cycle) = find_cycle(&edges) {
            let names: Vec<String> = cycle.iter().map(name).collect();
            panic!("{}: module cycle {} -> {}", src.display(), names.join(" -> "), names[0]);
        }
    }
}

#[test]
fn the_checker_sees_a_cycle() {
    let m = |s: &str| s.split("::").map(String::from).collect::<Module>();
    let graph = |e: &[(&str, &str)]| e.iter().map(|(a, b)| (m(a), m(b))).collect::<BTreeSet<_>>();
    // Before issue 11: the clap tree in `cli` named `cmd`'s arguments, `cmd::export` named
    // `cli::parse_numbers`.
    let before = graph(&[("cli", "cmd"), ("cmd", "cmd::export"), ("cmd::export", "cli")]);
    assert_eq!(find_cycle(&before).map(|c| c.len()), Some(3));
    let after = graph(&[("cli", "cmd"), ("cmd", "cmd::export"), ("cmd::export", "values")]);
    assert!(find_cycle(&after).is_none());
    let paths = named_paths(&m("cmd::export"), "use super::onnx_common::print; use crate::{exit::CliError, io};");
    assert_eq!(paths, [m("exit::CliError"), m("io"), m("cmd::onnx_common::print")]);
}
