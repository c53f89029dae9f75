//! The server's layering, checked (in the spirit of rust-analyzer's tidy tests): each
//! folder of `server/src` is a layer and may name only the layers below it and the
//! crates its module doc allows.
//!
//! ```text
//! cli ──► http ──► runtime ──► db ──► core ──► corral_sim, corral_protocol
//!            └───► files ──────┘
//! ```
//!
//! - SQL (`sqlx`) only in `db/` (and `error.rs`, whose `Error::Db` wraps sqlx's error);
//! - axum only in `http/` and `cli/`; anyhow only in `cli/` and `main.rs`;
//! - tokio nowhere in `core/` (pure rules), nor in `files/` (formats);
//! - no layer names a layer above it (so there are no circles between layers);
//! - no circles between the files of one layer either: inside each folder the files name
//!   each other one way only (`http/`: `routes` on top, the handlers, then `request`,
//!   `state`; see `server/src/http/mod.rs`).
//!
//! Comments and doc comments are not code: they may name anything; a file's
//! `#[cfg(test)]` module may use any crate (never a layer above), and what it names of
//! its own layer counts like the rest of the file (a test that needs a file above its
//! own belongs to that file, or to `tests/`).

use std::path::{Path, PathBuf};

const LAYERS: [&str; 6] = ["core", "db", "runtime", "files", "http", "cli"];

/// What each layer may not name: other layers of the crate, and crates.
fn forbidden(layer: &str) -> (&'static [&'static str], &'static [&'static str]) {
    match layer {
        "core" => (&["db", "runtime", "files", "http", "cli"], &["tokio", "sqlx", "axum", "axum_extra", "hyper", "anyhow"]),
        "db" => (&["runtime", "files", "http", "cli"], &["axum", "axum_extra", "hyper", "anyhow"]),
        "runtime" => (&["files", "http", "cli"], &["sqlx", "axum", "axum_extra", "hyper", "anyhow"]),
        "files" => (&["runtime", "http", "cli"], &["tokio", "sqlx", "axum", "axum_extra", "hyper", "anyhow"]),
        "http" => (&["cli"], &["sqlx", "anyhow"]),
        "cli" => (&[], &[]),
        // server/src/error.rs and lib.rs: below every layer.
        "root" => (&["runtime", "files", "http", "cli"], &["axum", "axum_extra", "hyper", "anyhow", "tokio"]),
        other => panic!("unknown layer {other}"),
    }
}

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

/// The code of a line: without its `//` comment (strings are left alone; a `//` inside
/// one only hides the rest of that line, which errs on the lenient side).
fn code(line: &str) -> &str {
    match line.find("//") {
        Some(i) => &line[..i],
        None => line,
    }
}

/// Whether `code` names the path root `name` (`name::`, `use name`, `name!`), as a
/// whole identifier.
fn names(code: &str, name: &str) -> bool {
    let bytes = code.as_bytes();
    let mut from = 0;
    while let Some(i) = code[from..].find(name) {
        let at = from + i;
        let end = at + name.len();
        let before_ok = at == 0 || !(bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_');
        // Only a path root counts: `foo::sqlx` is not the crate.
        let after = &code[end..];
        let as_path = after.starts_with("::") || after.starts_with('!');
        let after_use = code[..at].trim_end().ends_with("use") && after.starts_with([';', ' ', ':']);
        let preceded_by_path = code[..at].ends_with("::");
        if before_ok && (as_path || after_use) && !preceded_by_path {
            return true;
        }
        from = end;
    }
    false
}

/// `crate::LAYER` (or `super::super::LAYER`, which the crate does not use).
fn names_layer(code: &str, layer: &str) -> bool {
    let needle = format!("crate::{layer}");
    code.match_indices(&needle).any(|(i, _)| {
        let rest = &code[i + needle.len()..];
        !rest.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '_')
    })
}

fn violations(src: &Path) -> Vec<String> {
    let mut files = vec![];
    rust_files(src, &mut files);
    files.sort();
    let mut found = vec![];
    for file in &files {
        let rel = file.strip_prefix(src).unwrap();
        let first = rel.components().next().unwrap().as_os_str().to_str().unwrap();
        let layer = if rel.components().count() == 1 {
            if first == "main.rs" { "cli" } else { "root" }
        } else {
            assert!(LAYERS.contains(&first), "{} is in no layer: add it to a folder of {LAYERS:?}", rel.display());
            first
        };
        let (layers, crates) = forbidden(layer);
        let text = std::fs::read_to_string(file).unwrap();
        // A file's unit tests (its `#[cfg(test)]` module, last by convention) may use any
        // crate to drive it (tokio's test runtime, a pool to count rows); never a layer above.
        let mut in_tests = false;
        for (n, line) in text.lines().enumerate() {
            let c = code(line);
            in_tests |= c.trim() == "#[cfg(test)]";
            for l in layers {
                if names_layer(c, l) {
                    found.push(format!("{}:{}: {layer} names the layer above it, {l}: {}", rel.display(), n + 1, line.trim()));
                }
            }
            for k in crates.iter().filter(|_| !in_tests) {
                if names(c, k) {
                    found.push(format!("{}:{}: {layer} may not use {k}: {}", rel.display(), n + 1, line.trim()));
                }
            }
        }
    }
    found
}

/// One file of a layer naming another: (from, to, line of the first mention).
type Edge = (String, String, usize);

/// The identifier at the start of `s` (empty if none).
fn ident(s: &str) -> &str {
    let end = s.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(s.len());
    &s[..end]
}

/// The first identifier of each top-level item of the `{...}` group that `s` starts with
/// (`{a, b::c, d::{e, f}}` → a, b, d), nesting and line breaks allowed.
fn group_heads(s: &str) -> Vec<&str> {
    let mut heads = vec![];
    let mut depth = 0;
    let mut item_start = None;
    for (i, c) in s.char_indices() {
        match c {
            '{' => {
                depth += 1;
                if depth == 1 {
                    item_start = Some(i + 1);
                }
            }
            '}' | ',' if depth == 1 => {
                if let Some(st) = item_start.take() {
                    let h = ident(s[st..].trim_start());
                    if !h.is_empty() {
                        heads.push(h);
                    }
                }
                if c == '}' {
                    break;
                }
                item_start = Some(i + 1);
            }
            '}' => depth -= 1,
            _ => {}
        }
    }
    heads
}

/// The files of its own layer that `text` (the file `me` of layer `layer`, whose files are
/// `files`, without `.rs`; `mod` is `mod.rs`) names, each with the line of its first
/// mention: `crate::LAYER::FILE`, `use crate::LAYER::{a, b::c}` (a group over several lines
/// too), `super::FILE` (from the file's `#[cfg(test)]` module, `super::super::FILE`;
/// `super::` itself is the file there), and in `mod.rs` `self::FILE`. An item of `mod.rs`
/// (`crate::db::Pool`) is `mod`. Comments are not code.
fn names_of_layer(text: &str, layer: &str, files: &[String], me: &str) -> Vec<(String, usize)> {
    let mut code_text = String::new();
    let mut line_starts = vec![];
    let mut tests_from = usize::MAX;
    for line in text.lines() {
        line_starts.push(code_text.len());
        let c = code(line);
        if c.trim() == "#[cfg(test)]" && tests_from == usize::MAX {
            tests_from = code_text.len();
        }
        code_text.push_str(c);
        code_text.push('\n');
    }
    let line_of = |at: usize| line_starts.partition_point(|&s| s <= at);
    let is_ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let bytes = code_text.as_bytes();
    let crate_root = format!("crate::{layer}::");
    let mut found: Vec<(String, usize)> = vec![];
    let mut add = |name: &str, at: usize| {
        let name = if files.iter().any(|f| f == name) {
            name
        } else if name == "self" || (files.iter().any(|f| f == "mod") && !name.is_empty()) {
            "mod"
        } else {
            return;
        };
        if name != me && !found.iter().any(|(n, _)| n == name) {
            found.push((name.to_string(), line_of(at)));
        }
    };
    let mut roots: Vec<(usize, usize)> = vec![]; // (where the path starts, where its next segment starts)
    for (at, _) in code_text.match_indices(&crate_root) {
        if at == 0 || !is_ident(bytes[at - 1]) {
            roots.push((at, at + crate_root.len()));
        }
    }
    for (at, _) in code_text.match_indices("super::") {
        if (at > 0 && is_ident(bytes[at - 1])) || code_text[..at].ends_with("::") || me == "mod" {
            continue;
        }
        // How many `super::` in a row, and how many name the layer's folder from here.
        let mut end = at;
        let mut k = 0;
        while code_text[end..].starts_with("super::") {
            end += "super::".len();
            k += 1;
        }
        if k == if at >= tests_from { 2 } else { 1 } {
            roots.push((at, end));
        }
    }
    if me == "mod" {
        for (at, _) in code_text.match_indices("self::") {
            if at == 0 || !(is_ident(bytes[at - 1]) || code_text[..at].ends_with("::")) {
                roots.push((at, at + "self::".len()));
            }
        }
    }
    roots.sort();
    for (at, next) in roots {
        let rest = &code_text[next..];
        if rest.starts_with('{') {
            for h in group_heads(rest) {
                add(h, at);
            }
        } else {
            add(ident(rest), at);
        }
    }
    found
}

/// The circles between the files of one layer: for each folder of `src`, which of its
/// files names which (see [`names_of_layer`]); each circle as its chain, with the line
/// of each link.
fn circles(src: &Path) -> Vec<String> {
    let mut found = vec![];
    let mut layers: Vec<PathBuf> = std::fs::read_dir(src).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    layers.sort();
    for dir in layers {
        let layer = dir.file_name().unwrap().to_str().unwrap().to_string();
        let mut paths = vec![];
        rust_files(&dir, &mut paths);
        // Only the folder's own files: a file in a subfolder is part of its parent module.
        paths.retain(|p| p.parent() == Some(dir.as_path()));
        paths.sort();
        let files: Vec<String> = paths.iter().map(|p| p.file_stem().unwrap().to_str().unwrap().to_string()).collect();
        let mut edges: Vec<Edge> = vec![];
        for (path, me) in paths.iter().zip(&files) {
            let text = std::fs::read_to_string(path).unwrap();
            for (to, line) in names_of_layer(&text, &layer, &files, me) {
                edges.push((me.clone(), to, line));
            }
        }
        // Depth-first, in file order; an edge back to a file on the path closes a circle.
        fn visit(
            at: usize,
            files: &[String],
            edges: &[Edge],
            state: &mut [u8],
            path: &mut Vec<usize>,
            out: &mut Vec<Vec<usize>>,
        ) {
            state[at] = 1;
            path.push(at);
            for (_, to, _) in edges.iter().filter(|e| e.0 == files[at]) {
                let to = files.iter().position(|f| f == to).unwrap();
                match state[to] {
                    0 => visit(to, files, edges, state, path, out),
                    1 => {
                        let from = path.iter().position(|&p| p == to).unwrap();
                        out.push(path[from..].to_vec());
                    }
                    _ => {}
                }
            }
            path.pop();
            state[at] = 2;
        }
        let mut state = vec![0u8; files.len()];
        let mut found_here = vec![];
        while let Some(i) = state.iter().position(|&s| s == 0) {
            visit(i, &files, &edges, &mut state, &mut vec![], &mut found_here);
        }
        for circle in found_here {
            let mut chain: Vec<&str> = circle.iter().map(|&i| files[i].as_str()).collect();
            chain.push(chain[0]);
            let links: Vec<String> = chain
                .windows(2)
                .map(|w| {
                    let line = edges.iter().find(|e| e.0 == w[0] && e.1 == w[1]).unwrap().2;
                    format!("{}.rs:{line} names {}", w[0], w[1])
                })
                .collect();
            found.push(format!("{layer}: {} ({})", chain.join(" -> "), links.join("; ")));
        }
    }
    found
}

#[test]
fn no_circles_between_the_files_of_a_layer() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../server/src");
    let found = circles(&src);
    assert!(
        found.is_empty(),
        "files of one layer naming each other in a circle (move what both need into a file below them, \
         as http/request.rs and http/state.rs are for http/):\n{}",
        found.join("\n")
    );
}

#[test]
fn every_layer_names_only_what_is_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../server/src");
    let found = violations(&src);
    assert!(found.is_empty(), "layering violations (see server/src/lib.rs):\n{}", found.join("\n"));
}

#[test]
fn the_check_sees_what_it_must() {
    // The scanner itself: each of these must be caught, and none of the lenient cases.
    assert!(names("use sqlx::SqlitePool;", "sqlx"));
    assert!(names("    let r = sqlx::query(\"SELECT 1\")", "sqlx"));
    assert!(names("anyhow::bail!(\"x\")", "anyhow"));
    assert!(names("#[tokio::test]", "tokio"));
    assert!(names("use axum;", "axum"));
    assert!(!names("let my_sqlx::x = 1;", "sqlx"), "only a path root counts");
    assert!(!names("crate::db::Pool", "db"), "a path root only; layers are checked by names_layer");
    assert!(!names("mytokio::spawn()", "tokio"));
    assert!(!names("axum_extra::extract", "axum"), "axum_extra is its own crate");
    assert!(names_layer("use crate::http::state::App;", "http"));
    assert!(names_layer("crate::db::store::now_iso()", "db"));
    assert!(!names_layer("crate::dbx::y", "db"));
    assert_eq!(code("let x = 1; // sqlx::query"), "let x = 1; ");
    // And on a file tree: a core file with SQL and an upward import is reported twice.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("core")).unwrap();
    std::fs::write(
        dir.path().join("core/bad.rs"),
        "//! docs may say sqlx::query and crate::http\nuse crate::http::state::App;\nfn f() { sqlx::query(\"x\"); }\n\
         #[cfg(test)]\nmod tests {\n    #[tokio::test]\n    async fn t() { crate::cli::x(); }\n}\n",
    )
    .unwrap();
    let found = violations(dir.path());
    assert_eq!(found.len(), 3, "{found:?}");
    assert!(found[0].contains("core/bad.rs:2") && found[1].contains("core/bad.rs:3"), "{found:?}");
    assert!(found[2].contains("core/bad.rs:7") && found[2].contains("cli"), "tests may not reach up either: {found:?}");
}

#[test]
fn the_circle_check_sees_what_it_must() {
    let files: Vec<String> = ["mod", "a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let named =
        |text: &str, me: &str| -> Vec<String> { names_of_layer(text, "http", &files, me).into_iter().map(|(n, _)| n).collect() };
    assert_eq!(named("use crate::http::a::X;", "b"), ["a"]);
    assert_eq!(named("use crate::http::{\n    a::{X, Y},\n    c,\n};", "b"), ["a", "c"], "groups, over lines");
    assert_eq!(named("let p: crate::http::Pool = x; f(super::c::g());", "b"), ["mod", "c"]);
    assert_eq!(named("use crate::httpx::a; use mycrate::http::a; // crate::http::a", "b"), Vec::<String>::new());
    assert_eq!(named("use crate::db::a;", "b"), Vec::<String>::new(), "another layer is not a sibling");
    assert_eq!(named("use crate::http::b::X; use super::b;", "b"), Vec::<String>::new(), "itself");
    assert_eq!(named("#[cfg(test)]\nmod tests {\n    use super::*;\n    use super::c;\n}", "b"), Vec::<String>::new());
    assert_eq!(named("#[cfg(test)]\nmod tests {\n    use super::super::a;\n}", "b"), ["a"], "tests count");
    assert_eq!(named("pub mod a;\npub use self::c::X;", "mod"), ["c"], "mod.rs: `pub mod` is no import");

    // A file tree: a circle of two files inside `http/` (one link in a multi-line group),
    // a DAG beside it in `core/`, and comments naming anything.
    let dir = tempfile::tempdir().unwrap();
    for layer in ["http", "core"] {
        std::fs::create_dir_all(dir.path().join(layer)).unwrap();
    }
    let write = |p: &str, text: &str| std::fs::write(dir.path().join(p), text).unwrap();
    write("http/mod.rs", "//! state -> ws -> state would be a circle\npub mod state;\npub mod ws;\npub mod routes;\n");
    write("http/state.rs", "use crate::http::{\n    ws::SeatHolder,\n};\npub struct App;\n");
    write("http/ws.rs", "//! crate::http::routes is above\nuse crate::http::state::App;\n");
    write("http/routes.rs", "use crate::http::{state::App, ws};\n");
    write("core/flow.rs", "use crate::core::rooms::Spec;\nuse super::limits;\n");
    write("core/rooms.rs", "use crate::core::limits::shown;\n// crate::core::flow\n");
    write("core/limits.rs", "pub fn shown() {}\n#[cfg(test)]\nmod tests {\n    use super::*;\n}\n");
    let found = circles(dir.path());
    assert_eq!(found, ["http: state -> ws -> state (state.rs:1 names ws; ws.rs:2 names state)"], "{found:?}");
    // The same circle closed by a test module.
    write("http/ws.rs", "fn f() {}\n#[cfg(test)]\nmod tests {\n    use super::super::state::App;\n}\n");
    let found = circles(dir.path());
    assert_eq!(found, ["http: state -> ws -> state (state.rs:1 names ws; ws.rs:4 names state)"], "{found:?}");
    // And with ws naming nothing of http/, a DAG: nothing.
    write("http/ws.rs", "fn f() {}\n");
    assert_eq!(circles(dir.path()), Vec::<String>::new());
}
