//! Compiles `cpp/shim.cpp`: a C ABI over `ruckig::Ruckig<8>` that never allocates after
//! construction. The Ruckig solver objects (`position_*.cpp`, `velocity_*.cpp`, `brake.cpp`) come
//! from the `ruckig` crate's own compiled library; the headers they match are taken from that
//! same crate's source on disk, so nothing from outside is copied into this repository.
//!
//! Finding that source without asking cargo: `ruckig` declares no `links` key, so cargo hands
//! its location to nobody. Its one `links` dependency, `cxx` (`links = "cxxbridge1"`), does: a
//! direct dependent receives `DEP_CXXBRIDGE1_HEADER = <cxx source>/include/cxx.h`. `cxx` and
//! `ruckig` come from the same source (crates.io), and cargo unpacks every package of a source
//! side by side under one directory before it builds anything: `<dir>/<name>-<version>` in the
//! registry cache, `<dir>/<name>` (or versioned) in a `cargo vendor` tree. So ruckig's headers
//! sit at a path derived from what cargo passed in, with no listing or query of the cargo cache,
//! no subprocess and no network (an earlier version ran `cargo metadata --offline`, which
//! failed on a fresh cargo cache that did not yet hold the workspace's dev-dependencies).
//! `PARTA_RUCKIG_DIR` overrides the derivation for layouts where ruckig comes from elsewhere
//! (a `[patch]` path or a git source).

use std::path::{Path, PathBuf};

/// The exact version pinned in Cargo.toml; the headers must be that package's.
const RUCKIG_VERSION: &str = "0.19.4";

fn main() {
    let ruckig_dir = ruckig_package_dir();
    let include = ruckig_dir.join("include");
    cc::Build::new()
        .cpp(true)
        .std("c++20")
        .include(&include)
        .include(ruckig_dir.join("third_party"))
        // The same configuration the ruckig crate compiles its objects with, so the shim's
        // view of `ruckig::Ruckig` matches theirs (one definition). The cloud client is
        // compiled in but never reached: the shim sets no intermediate waypoints.
        .define("WITH_CLOUD_CLIENT", "ON")
        .file("cpp/shim.cpp")
        .warnings(true)
        .compile("parta_ruckig_shim");
    println!("cargo:rerun-if-changed=cpp");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed={}", include.display());
    println!("cargo:rerun-if-env-changed=PARTA_RUCKIG_DIR");
}

/// The source directory of the `ruckig` package this crate compiles against.
fn ruckig_package_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("PARTA_RUCKIG_DIR") {
        let dir = PathBuf::from(dir);
        return check_ruckig_dir(&dir).unwrap_or_else(|why| {
            panic!(
                "parta-motion build: PARTA_RUCKIG_DIR={}: {why}",
                dir.display()
            )
        });
    }
    let cxx_header = std::env::var_os("DEP_CXXBRIDGE1_HEADER").unwrap_or_else(|| {
        panic!(
            "parta-motion build: cargo did not pass DEP_CXXBRIDGE1_HEADER (the `cxx` \
             dependency's header path, from which the ruckig headers are found); is `cxx` still \
             a direct dependency in Cargo.toml?"
        )
    });
    let cxx_header = PathBuf::from(cxx_header);
    // <source dir>/<cxx package>/include/cxx.h
    let source_dir = cxx_header
        .parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .unwrap_or_else(|| {
            panic!(
                "parta-motion build: DEP_CXXBRIDGE1_HEADER={} is not <dir>/<cxx>/include/cxx.h",
                cxx_header.display()
            )
        });
    let candidates = [
        source_dir.join(format!("ruckig-{RUCKIG_VERSION}")),
        source_dir.join("ruckig"),
    ];
    let mut reasons = Vec::new();
    for dir in &candidates {
        match check_ruckig_dir(dir) {
            Ok(dir) => return dir,
            Err(why) => reasons.push(format!("{}: {why}", dir.display())),
        }
    }
    panic!(
        "parta-motion build: the ruckig {RUCKIG_VERSION} sources are not beside the cxx \
         sources ({}); set PARTA_RUCKIG_DIR to the ruckig package directory. Tried:\n  {}",
        source_dir.display(),
        reasons.join("\n  ")
    );
}

/// `dir` if it holds the pinned ruckig version with its headers, else why not.
fn check_ruckig_dir(dir: &Path) -> Result<PathBuf, String> {
    let manifest = dir.join("Cargo.toml");
    let text = std::fs::read_to_string(&manifest).map_err(|e| format!("no Cargo.toml ({e})"))?;
    let package = format!("\n{text}");
    let package = package
        .split("\n[")
        .find(|section| section.starts_with("package]"))
        .ok_or("Cargo.toml has no [package] section")?;
    let is_ruckig = package
        .lines()
        .any(|line| line.replace(' ', "") == "name=\"ruckig\"");
    let version_line = format!("version=\"{RUCKIG_VERSION}\"");
    let is_pinned_version = package
        .lines()
        .any(|line| line.replace(' ', "") == version_line);
    if !is_ruckig || !is_pinned_version {
        return Err(format!("not the ruckig {RUCKIG_VERSION} package"));
    }
    if !dir.join("include/ruckig/ruckig.hpp").is_file() {
        return Err("no include/ruckig/ruckig.hpp".into());
    }
    Ok(dir.to_path_buf())
}
