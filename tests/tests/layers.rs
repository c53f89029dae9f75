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
//! - no layer names a layer above it (so there are no circles).
//!
//! Comments and doc comments are not code: they may name anything; a file's
//! `#[cfg(test)]` module may use any crate (never a layer above).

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
