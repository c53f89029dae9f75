//! Embeds the built web client (`web-client/dist`, when it exists at build time) into the
//! binary, so `corral serve` serves it from any directory: `$OUT_DIR/web_assets.rs` holds
//! `WEB_ASSETS`, one `(path, bytes)` per file. Without a build of the client the table is
//! empty and the server serves `--web` from disk (or the demo page).

use std::path::{Path, PathBuf};

fn walk(dir: &Path, base: &Path, out: &mut Vec<(String, PathBuf)>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            println!("cargo:rerun-if-changed={}", p.display());
            walk(&p, base, out);
        } else if let Ok(rel) = p.strip_prefix(base) {
            println!("cargo:rerun-if-changed={}", p.display());
            out.push((rel.to_string_lossy().replace('\\', "/"), p.clone()));
        }
    }
}

fn main() {
    let dist = Path::new(env!("CARGO_MANIFEST_DIR")).join("../web-client/dist");
    println!("cargo:rerun-if-changed={}", dist.display());
    let mut files = Vec::new();
    if dist.join("index.html").is_file() {
        walk(&dist, &dist, &mut files);
    }
    files.sort();
    let mut src =
        String::from("/// The built web client: (path under dist/, bytes).\npub static WEB_ASSETS: &[(&str, &[u8])] = &[\n");
    for (rel, path) in &files {
        let abs = path.canonicalize().unwrap_or(path.clone());
        src.push_str(&format!("    ({rel:?}, include_bytes!({:?})),\n", abs.display().to_string()));
    }
    src.push_str("];\n");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR")).join("web_assets.rs");
    std::fs::write(out, src).expect("write web_assets.rs");
}
