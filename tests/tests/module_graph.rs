//! No module cycle inside any crate of the repository (issue 11): at every level of each crate's
//! module tree, the sibling modules depend on each other without a cycle.
//!
//! A module is a file (`a/b.rs` or `a/b/mod.rs` is `a::b`; `lib.rs` and `main.rs` are the root;
//! `src/bin/` holds other crates and is skipped). Module `A` depends on `B` when a file of `A`
//! names `crate::…B…` or `super::…B…` in code, groups included (`crate::blob::{bind::X, view::Y}`
//! names `blob::bind` and `blob::view`). Comments are not read, so a path in a doc comment does
//! not count, and neither do inline `#[cfg(test)] mod … { }` blocks (test modules in files of their
//! own, like `nn/conformance_tests.rs`, are read). A module naming its own ancestor or
//! descendant (`io::tum` using `io::FileError`, a facade dispatching to its children) is
//! containment, not layering; any other reference is an edge between the two siblings below the
//! nearest common ancestor: `blob::bind::conv` naming `blob::view::Model` is the edge
//! `blob::bind → blob::view`, and `model::exec` naming `blob::bind` is `model → blob`.
//!
//! What it cannot see: a dependency through an ancestor's re-export (`crate::nn::FastRequant`
//! from inside `nn::int8` names `nn`, the ancestor), and calls of inherent methods defined in
//! another module (`Model::parse` is in `blob::parse`, `Model` in `blob::view`). The test prints
//! the edges it found.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

/// Every `.rs` file under `src` with its module path (several files can be one module: the
/// crate root of a library with a binary).
fn modules(src: &Path) -> Vec<(Module, PathBuf)> {
    let mut out = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() && path != src.join("bin") {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).unwrap().with_extension("");
                let mut m: Module = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
                if m.last().is_some_and(|l| l == "mod" || l == "lib" || l == "main") {
                    m.pop();
                }
                out.push((m, path));
            }
        }
    }
    out.sort();
    out
}

/// The code of a file without its comments and without `#[cfg(test)]` modules.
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
    strip_test_modules(&out)
}

/// `code` without the items `#[cfg(test)] mod name { … }` (braces balanced).
fn strip_test_modules(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = &rest[at + "#[cfg(test)]".len()..];
        let item = after.trim_start();
        let inline_mod = item.strip_prefix("mod ").or_else(|| item.strip_prefix("pub mod ")).and_then(|m| {
            let brace = m.find(['{', ';'])?;
            (m.as_bytes()[brace] == b'{').then_some(&m[brace..])
        });
        let Some(body) = inline_mod else {
            out.push_str("#[cfg(test)]");
            rest = after;
            continue;
        };
        let mut depth = 0usize;
        let end = body
            .char_indices()
            .find(|&(_, c)| {
                depth = match c {
                    '{' => depth + 1,
                    '}' => depth - 1,
                    _ => depth,
                };
                depth == 0
            })
            .map_or(body.len(), |(i, _)| i + 1);
        rest = &body[end..];
    }
    out.push_str(rest);
    out
}

fn is_word(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The paths a file of `module` names from `crate::` or `super::`, as absolute segment lists,
/// groups expanded.
fn named_paths(module: &Module, code: &str) -> Vec<Module> {
    let mut out = Vec::new();
    for (start, root) in code
        .match_indices("crate::")
        .map(|(i, _)| (i, "crate"))
        .chain(code.match_indices("super::").map(|(i, _)| (i, "super")))
    {
        if start > 0 && code[..start].ends_with(|c: char| is_word(c) || c == ':' || c == '$') {
            continue; // `$crate::`, `foo_crate::`, or the second `super::` of `super::super::`
        }
        let mut base: Module =
            if root == "crate" { Vec::new() } else { module[..module.len().saturating_sub(1)].to_vec() };
        let mut rest = &code[start + root.len() + 2..];
        while let Some(r) = rest.strip_prefix("super::") {
            base.pop();
            rest = r;
        }
        tree(base, rest, &mut out);
    }
    out
}

/// Parses the use tree at the start of `text` (what follows `crate::` or `super::`), pushing every
/// full path below `prefix` into `out`; returns the number of bytes read.
fn tree(mut prefix: Module, text: &str, out: &mut Vec<Module>) -> usize {
    let blank = |t: &str| t.len() - t.trim_start().len();
    let mut pos = 0;
    loop {
        if text[pos..].starts_with('{') {
            pos += 1;
            loop {
                pos += blank(&text[pos..]);
                if text[pos..].starts_with('}') {
                    return pos + 1;
                }
                let read = tree(prefix.clone(), &text[pos..], out);
                pos += read;
                pos += blank(&text[pos..]);
                if text[pos..].starts_with(',') {
                    pos += 1;
                } else {
                    return pos + usize::from(text[pos..].starts_with('}'));
                }
                if read == 0 {
                    return pos;
                }
            }
        }
        let rest = &text[pos..];
        let len = rest.find(|c: char| !is_word(c)).unwrap_or(rest.len());
        if len == 0 {
            if !prefix.is_empty() {
                out.push(prefix);
            }
            return pos;
        }
        if &rest[..len] != "self" {
            prefix.push(rest[..len].to_string());
        }
        pos += len;
        if text[pos..].starts_with("::") {
            pos += 2;
        } else {
            out.push(prefix);
            return pos;
        }
    }
}

/// The sibling-level dependency edges of the crate in `src` (module docs).
fn edges(src: &Path) -> BTreeSet<(Module, Module)> {
    let files = modules(src);
    let mods: BTreeSet<Module> = files.iter().map(|(m, _)| m.clone()).collect();
    let mut out = BTreeSet::new();
    for (m, path) in &files {
        let text = code(&std::fs::read_to_string(path).unwrap());
        for p in named_paths(m, &text) {
            let target = (0..=p.len()).rev().map(|i| p[..i].to_vec()).find(|q| mods.contains(q));
            let Some(target) = target else { continue };
            let common = m.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common == m.len() || common == target.len() {
                continue; // ancestor or descendant
            }
            out.insert((m[..=common].to_vec(), target[..=common].to_vec()));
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

/// Every crate's `src/`, from the repository root.
const CRATES: [&str; 8] = [
    "coordinet-app/src",
    "coordinet-core/src",
    "coordinet-ekf/src",
    "coordinet-fw/src",
    "host-tools/src",
    "host-tools/convert/src",
    "host-tools/synth/src",
    "tests/src",
];

#[test]
fn no_module_cycle_in_any_crate() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for src in CRATES.map(|c| root.join(c)) {
        let edges = edges(&src);
        println!("{}: {} edges", src.display(), edges.len());
        for (a, b) in &edges {
            println!("  {} -> {}", name(a), name(b));
        }
        assert!(edges.len() > 1, "{}: the parser found almost no edges", src.display());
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
    // `cli::parse_numbers` (the sibling edge `cmd → cli`).
    let before = graph(&[("cli", "cmd"), ("cmd", "cli")]);
    assert_eq!(find_cycle(&before).map(|c| c.len()), Some(2));
    let after = graph(&[("cli", "cmd"), ("cmd", "values")]);
    assert!(find_cycle(&after).is_none());
    let paths = named_paths(
        &m("cmd::export"),
        "use super::onnx_common::print; use crate::{exit::CliError, io::{self, tum::Reader}}; crate::blob::{bind::X, view::Y};",
    );
    let want = ["exit::CliError", "io", "io::tum::Reader", "blob::bind::X", "blob::view::Y", "cmd::onnx_common::print"];
    assert_eq!(paths, want.map(m));
}

#[test]
fn edges_come_from_real_source_and_skip_tests_and_comments() {
    // Two leaf modules of one folder naming each other, one only in a doc comment and one in a
    // test module: neither counts; then a real cycle does.
    let dir = std::env::temp_dir().join(format!("module-graph-{}", std::process::id()));
    let src = dir.join("src");
    std::fs::create_dir_all(src.join("nn/int8")).unwrap();
    let write = |f: &str, text: &str| std::fs::write(src.join(f), text).unwrap();
    write("lib.rs", "pub mod nn;\n");
    write("nn/mod.rs", "pub mod int8;\n");
    write("nn/int8/mod.rs", "mod gemm;\nmod pointwise;\n");
    write("nn/int8/gemm.rs", "use super::pointwise::run;\n");
    write(
        "nn/int8/pointwise.rs",
        "/// Unlike [`super::gemm`].\n#[cfg(test)]\nmod tests { use super::super::gemm::x; }\n",
    );
    let e = edges(&src);
    assert_eq!(e, graph_of(&[("nn::int8::gemm", "nn::int8::pointwise")]));
    assert!(find_cycle(&e).is_none());
    write("nn/int8/pointwise.rs", "pub fn run() { crate::nn::int8::gemm::x() }\n");
    assert_eq!(find_cycle(&edges(&src)).map(|c| c.len()), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn graph_of(e: &[(&str, &str)]) -> BTreeSet<(Module, Module)> {
    let m = |s: &str| s.split("::").map(String::from).collect::<Module>();
    e.iter().map(|(a, b)| (m(a), m(b))).collect()
}
