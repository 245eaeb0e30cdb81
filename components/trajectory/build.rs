//! Compiles `cpp/shim.cpp`: a C ABI over `ruckig::Ruckig<8>` that never allocates after
//! construction. The Ruckig solver objects (`position_*.cpp`, `velocity_*.cpp`, `brake.cpp`) come
//! from the `ruckig` crate's own compiled library; the headers they match are taken from that
//! same crate's source on disk (`<ruckig package dir>/include`), found through
//! `cargo metadata`, so nothing from outside is copied into this repository.

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let include = ruckig_include_dir();
    let third_party = include
        .parent()
        .map(|dir| dir.join("third_party"))
        .unwrap_or_default();
    cc::Build::new()
        .cpp(true)
        .std("c++20")
        .include(&include)
        .include(&third_party)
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
}

/// The `include/` directory of the `ruckig` package this crate depends on, from the resolved
/// dependency graph (`$CARGO metadata`, offline: the dependency's source is already on disk
/// because cargo builds it before running this script).
fn ruckig_include_dir() -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let manifest_dir = PathBuf::from(
        std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"),
    );
    let manifest = manifest_dir.join("Cargo.toml");
    // `--filter-platform`: without it metadata also wants packages of dependency edges that
    // never apply (e.g. cxx's `cfg(any())` build-dependency on cxxbridge-cmd), which are not on
    // disk, and `--offline` then fails.
    let target = std::env::var("TARGET").expect("cargo sets TARGET");
    let output = Command::new(&cargo)
        .args(["metadata", "--format-version", "1", "--offline"])
        .args(["--filter-platform", &target, "--manifest-path"])
        .arg(&manifest)
        .output()
        .unwrap_or_else(|e| {
            panic!("parta-trajectory build: could not run `{cargo:?} metadata`: {e}")
        });
    if !output.status.success() {
        panic!(
            "parta-trajectory build: `cargo metadata --offline` failed ({}); it is needed to find \
             the `ruckig` crate's C++ headers:\n{}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let metadata: serde_json::Value = serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("parta-trajectory build: cargo metadata is not JSON: {e}"));
    let packages = metadata["packages"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default();
    let manifest_of = |id: &str| {
        packages
            .iter()
            .find(|p| p["id"].as_str() == Some(id))
            .and_then(|p| p["manifest_path"].as_str())
            .map(PathBuf::from)
    };
    // This package's node in the resolved graph, then its dependency named `ruckig`.
    let this_id = packages
        .iter()
        .find(|p| p["manifest_path"].as_str().map(Path::new) == Some(manifest.as_path()))
        .and_then(|p| p["id"].as_str())
        .unwrap_or_else(|| {
            panic!(
                "parta-trajectory build: {} not found in cargo metadata",
                manifest.display()
            )
        });
    let ruckig_manifest = metadata["resolve"]["nodes"]
        .as_array()
        .and_then(|nodes| nodes.iter().find(|n| n["id"].as_str() == Some(this_id)))
        .and_then(|node| node["deps"].as_array())
        .and_then(|deps| deps.iter().find(|d| d["name"].as_str() == Some("ruckig")))
        .and_then(|dep| dep["pkg"].as_str())
        .and_then(manifest_of)
        .unwrap_or_else(|| {
            panic!(
                "parta-trajectory build: the `ruckig` dependency is missing from the resolved \
                 graph of `cargo metadata`; its headers are needed to compile cpp/shim.cpp"
            )
        });
    let include = ruckig_manifest
        .parent()
        .map(|dir| dir.join("include"))
        .unwrap_or_default();
    if !include.join("ruckig").join("ruckig.hpp").is_file() {
        panic!(
            "parta-trajectory build: the ruckig crate at {} has no include/ruckig/ruckig.hpp",
            ruckig_manifest.display()
        );
    }
    include
}
