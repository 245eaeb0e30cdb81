//! Regenerates the URDF fixtures: the primitive cabinet under `tests/fixtures/cabinet/` and its
//! mesh twin under the repository's `assets/mesh-cabinet/` (what `launch/mesh-cabinet.toml`
//! loads).
//!
//! `cargo run -p parta-world --example write_fixture`

fn main() -> Result<(), parta_world::WorldError> {
    let crate_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = parta_world::urdf::write_fixture(crate_dir.join("tests/fixtures/cabinet"))?;
    println!("wrote {}", path.display());
    let path =
        parta_world::mesh_fixture::write_mesh_fixture(crate_dir.join("../../assets/mesh-cabinet"))?;
    println!("wrote {}", path.display());
    Ok(())
}
