//! Regenerates the URDF test fixture under `tests/fixtures/cabinet/`.
//!
//! `cargo run -p parta-world --example write_fixture`

fn main() -> Result<(), parta_world::WorldError> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cabinet");
    let path = parta_world::urdf::write_fixture(&dir)?;
    println!("wrote {}", path.display());
    Ok(())
}
