//! Build script: the program's identity for `reproduce`'s stage keys and reports.
//!
//! `DYNA_LFLH_CODE_FINGERPRINT` is a SHA-256 of every file of the workspace's `crates/` and
//! `data/` directories and its `Cargo.toml` and `Cargo.lock` (relative paths and bytes, in
//! sorted order): any change to the code, the embedded data or the dependency versions gives
//! a new fingerprint, committed or not, so a cached stage never outlives the code that made
//! it. `DYNA_LFLH_COMMIT` is the git commit the build came from ("unknown" outside a git
//! checkout), with `-dirty` when tracked files differ from it.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::Command;

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let root = manifest
        .parent()
        .and_then(Path::parent)
        .expect("crates/cli sits two levels below the workspace root")
        .to_path_buf();
    let mut files = Vec::new();
    for d in ["crates", "data"] {
        walk(&root.join(d), &mut files);
        println!("cargo:rerun-if-changed={}", root.join(d).display());
    }
    for f in ["Cargo.toml", "Cargo.lock"] {
        files.push(root.join(f));
        println!("cargo:rerun-if-changed={}", root.join(f).display());
    }
    let mut rel: Vec<(String, PathBuf)> = files
        .into_iter()
        .filter_map(|p| {
            let r = p
                .strip_prefix(&root)
                .ok()?
                .to_string_lossy()
                .replace('\\', "/");
            Some((r, p))
        })
        .collect();
    rel.sort();
    let mut h = Sha256::new();
    for (r, p) in &rel {
        let Ok(bytes) = std::fs::read(p) else {
            continue;
        };
        h.update((r.len() as u64).to_le_bytes());
        h.update(r.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    let fp: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=DYNA_LFLH_CODE_FINGERPRINT={fp}");

    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(&root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = match git(&["rev-parse", "HEAD"]) {
        Some(c) if !c.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{c}-dirty") } else { c }
        }
        _ => "unknown".to_string(),
    };
    println!("cargo:rustc-env=DYNA_LFLH_COMMIT={commit}");
    // A new commit moves the branch's ref (HEAD itself only names the branch).
    for f in [".git/HEAD", ".git/index"] {
        if root.join(f).exists() {
            println!("cargo:rerun-if-changed={}", root.join(f).display());
        }
    }
}
