//! Mesh geometry of URDF links, as assets ship it: OBJ and STL files named by a path relative to
//! the URDF, an absolute path, a `file://` URI or a ROS `package://NAME/...` URI, with the
//! URDF's `scale`.
//!
//! What a mesh becomes:
//! - on a **root link** (fixed to the world): one exact triangle mesh per mesh in the file;
//! - on a **moving link**: convex pieces, because contacts between a moving triangle mesh and the
//!   gripper are neither robust nor cheap. The file's triangles are split into connected pieces
//!   (vertices welded by position, so STL's unshared corners connect); a piece that is convex
//!   already (its volume within 2 % of its hull's: a shipped convex decomposition, a panel, a
//!   bar) is its own hull; any other is decomposed with V-HACD, once: its hulls are cached under
//!   [`AssetOptions::decomposition_cache`], keyed by the SHA-256 of the file's bytes, the scale,
//!   the piece and the decomposition's parameters, so a changed mesh is decomposed again and an
//!   unchanged one loads in milliseconds.
//!
//! The camera renders the colliders (it casts rays against them), so what it sees is what the
//! gripper touches; visual meshes are used only for links without `<collision>`.

use std::path::{Path, PathBuf};

use rapier3d::math::Vector;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::SharedShape;
use sha2::{Digest, Sha256};

use crate::error::{Result, WorldError};

/// The environment variable ROS users set to their packages' parent directories.
pub const PACKAGE_PATH_ENV: &str = "ROS_PACKAGE_PATH";

/// A signed axis of an asset's own frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AssetAxis {
    /// `+x`
    #[serde(rename = "+x")]
    PosX,
    /// `-x`
    #[serde(rename = "-x")]
    NegX,
    /// `+y`
    #[serde(rename = "+y")]
    PosY,
    /// `-y`
    #[serde(rename = "-y")]
    NegY,
    /// `+z`
    #[serde(rename = "+z")]
    PosZ,
    /// `-z`
    #[serde(rename = "-z")]
    NegZ,
}

impl std::str::FromStr for AssetAxis {
    type Err = String;

    /// `+x`, `-x`, ... `-z` (as in the sim's settings).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        serde_json::from_value(serde_json::Value::String(s.trim().to_owned()))
            .map_err(|_| format!("{s:?} is no axis: one of +x, -x, +y, -y, +z, -z"))
    }
}

impl AssetAxis {
    /// The axis as a unit vector of the asset's frame.
    pub fn unit(self) -> Vector {
        match self {
            Self::PosX => Vector::X,
            Self::NegX => -Vector::X,
            Self::PosY => Vector::Y,
            Self::NegY => -Vector::Y,
            Self::PosZ => Vector::Z,
            Self::NegZ => -Vector::Z,
        }
    }
}

/// Where meshes are found and their decompositions kept, and how an asset is placed.
#[derive(Debug, Clone, PartialEq)]
pub struct AssetOptions {
    /// Directories `package://NAME/REST` resolves against, in order: `DIR/NAME/REST`, or
    /// `DIR/REST` when `DIR` itself is named `NAME`. After them, the URDF's own ancestors named
    /// `NAME` (a URDF inside its package finds its meshes without any path).
    pub package_path: Vec<PathBuf>,
    /// Directory of cached convex decompositions; `None` decomposes on every load.
    pub decomposition_cache: Option<PathBuf>,
    /// The asset's up (`+y` for y-up assets); it becomes the object frame's `+z`.
    pub up_axis: AssetAxis,
    /// The asset's front (the side its doors open to); it becomes the object frame's `+x`.
    pub front_axis: AssetAxis,
    /// Uniform scale of the whole asset (0.01 for one authored in centimetres).
    pub scale: f32,
    /// Move the asset so its bounding box stands on the floor, centred on the object origin
    /// (for assets whose origin is their centre, as PartNet-Mobility's are).
    pub place_on_floor: bool,
}

impl Default for AssetOptions {
    fn default() -> Self {
        Self {
            package_path: Vec::new(),
            decomposition_cache: None,
            up_axis: AssetAxis::PosZ,
            front_axis: AssetAxis::PosX,
            scale: 1.0,
            place_on_floor: false,
        }
    }
}

impl AssetOptions {
    /// The package path from [`PACKAGE_PATH_ENV`] and the user's cache directory
    /// ([`default_cache_dir`]); the asset as authored (z up, x front, metres, not moved).
    pub fn from_env() -> Self {
        Self::from_variables(
            std::env::var_os(PACKAGE_PATH_ENV).as_deref(),
            std::env::var_os("XDG_CACHE_HOME").as_deref(),
            std::env::var_os("HOME").as_deref(),
        )
    }

    /// [`AssetOptions::from_env`] with the variables given: the package path, XDG's cache
    /// home, the home directory.
    pub fn from_variables(
        package_path: Option<&std::ffi::OsStr>,
        xdg_cache_home: Option<&std::ffi::OsStr>,
        home: Option<&std::ffi::OsStr>,
    ) -> Self {
        Self {
            package_path: package_path
                .map(|v| {
                    std::env::split_paths(v)
                        .filter(|p| !p.as_os_str().is_empty())
                        .collect()
                })
                .unwrap_or_default(),
            decomposition_cache: cache_dir(xdg_cache_home, home),
            ..Self::default()
        }
    }

    /// The rotation from the asset's frame to the object frame (up → `+z`, front → `+x`), or
    /// why there is none.
    pub fn orientation(&self) -> std::result::Result<rapier3d::math::Rotation, String> {
        let (up, front) = (self.up_axis.unit(), self.front_axis.unit());
        // Unit axes: their dot product is exactly 0 when perpendicular.
        if up.dot(front) != 0.0 {
            return Err(format!(
                "up_axis {:?} and front_axis {:?} must be perpendicular",
                self.up_axis, self.front_axis
            ));
        }
        // The object frame's axes, seen in the asset's frame.
        let left = up.cross(front);
        let asset_from_object = rapier3d::math::Mat3::from_cols(front, left, up);
        Ok(rapier3d::math::Rotation::from_mat3(&asset_from_object).inverse())
    }
}

/// `$XDG_CACHE_HOME/parta/convex`, else `$HOME/.cache/parta/convex`.
pub fn default_cache_dir() -> Option<PathBuf> {
    cache_dir(
        std::env::var_os("XDG_CACHE_HOME").as_deref(),
        std::env::var_os("HOME").as_deref(),
    )
}

fn cache_dir(
    xdg_cache_home: Option<&std::ffi::OsStr>,
    home: Option<&std::ffi::OsStr>,
) -> Option<PathBuf> {
    // XDG: a relative XDG_CACHE_HOME is invalid and ignored.
    let base = xdg_cache_home
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| home.map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("parta").join("convex"))
}

/// A mesh reference in a URDF, for errors that name it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MeshRef<'a> {
    pub urdf: &'a Path,
    pub link: &'a str,
    pub uri: &'a str,
}

impl MeshRef<'_> {
    pub fn error(&self, reason: impl Into<String>) -> WorldError {
        WorldError::Mesh {
            urdf: self.urdf.to_path_buf(),
            link: self.link.to_string(),
            uri: self.uri.to_string(),
            reason: reason.into(),
        }
    }
}

/// The file a mesh reference names.
pub(crate) fn resolve(mesh: &MeshRef, package_path: &[PathBuf]) -> Result<PathBuf> {
    let urdf_dir = mesh.urdf.parent().unwrap_or(Path::new("."));
    let path = if let Some(rest) = mesh.uri.strip_prefix("package://") {
        let (package, within) = rest
            .split_once('/')
            .filter(|(p, w)| !p.is_empty() && !w.is_empty())
            .ok_or_else(|| mesh.error("a package URI is package://NAME/PATH"))?;
        let on_path = package_path.iter().flat_map(|dir| {
            let named = dir.file_name().is_some_and(|n| n == package);
            [
                Some(dir.join(package).join(within)),
                named.then(|| dir.join(within)),
            ]
        });
        let ancestors = urdf_dir
            .ancestors()
            .filter(|a| a.file_name().is_some_and(|n| n == package))
            .map(|a| Some(a.join(within)));
        match on_path.chain(ancestors).flatten().find(|p| p.is_file()) {
            Some(p) => p,
            None => {
                let searched = package_path
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(":");
                return Err(mesh.error(format!(
                    "package `{package}` has no {within} on the package path [{searched}] nor \
                     above the URDF (add its parent directory with --package-path or \
                     {PACKAGE_PATH_ENV})"
                )));
            }
        }
    } else if let Some(absolute) = mesh.uri.strip_prefix("file://") {
        PathBuf::from(absolute)
    } else if Path::new(mesh.uri).is_absolute() {
        PathBuf::from(mesh.uri)
    } else {
        urdf_dir.join(mesh.uri)
    };
    if !path.is_file() {
        return Err(mesh.error(format!("{} does not exist", path.display())));
    }
    Ok(path)
}

/// The mesh formats read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Format {
    Obj,
    Stl,
}

/// The format of `path` by its extension, or why it is not read.
pub(crate) fn format_of(path: &Path) -> std::result::Result<Format, String> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "obj" => Ok(Format::Obj),
        "stl" => Ok(Format::Stl),
        "dae" => Err(
            "COLLADA (.dae) is not read: export the mesh as OBJ or STL (e.g. with Blender or \
             meshlab) and point the URDF at that"
                .into(),
        ),
        other => Err(format!(
            "unsupported mesh format {:?}: OBJ and STL are read",
            if other.is_empty() { "(none)" } else { other }
        )),
    }
}

/// One mesh of a file, scaled: vertices and triangles.
struct Piece {
    vertices: Vec<Vector>,
    triangles: Vec<[u32; 3]>,
}

fn read_pieces(mesh: &MeshRef, path: &Path, bytes: &[u8], scale: Vector) -> Result<Vec<Piece>> {
    let scene = rapier3d_meshloader::mesh_loader::Loader::default()
        .load_from_slice(bytes, path)
        .map_err(|e| mesh.error(format!("{}: {e}", path.display())))?;
    let pieces: Vec<Piece> = scene
        .meshes
        .into_iter()
        .filter(|m| !m.faces.is_empty())
        .map(|m| Piece {
            vertices: m
                .vertices
                .iter()
                .map(|v| Vector::from_array(*v) * scale)
                .collect(),
            triangles: m.faces,
        })
        .collect();
    if pieces.is_empty() {
        return Err(mesh.error(format!("{}: no triangles", path.display())));
    }
    for (i, p) in pieces.iter().enumerate() {
        if let Some(bad) = p
            .triangles
            .iter()
            .flatten()
            .find(|&&v| v as usize >= p.vertices.len())
        {
            return Err(mesh.error(format!(
                "{}: mesh {i} names vertex {bad} of {}",
                path.display(),
                p.vertices.len()
            )));
        }
        if p.vertices.iter().any(|v| !v.is_finite()) {
            return Err(mesh.error(format!(
                "{}: mesh {i} has a non-finite vertex",
                path.display()
            )));
        }
    }
    Ok(pieces)
}

/// The decomposition's parameters: V-HACD's defaults but a finer voxel grid, so thin panels
/// (a 2 cm door of 60 cm) keep their thickness.
fn vhacd_parameters() -> VHACDParameters {
    VHACDParameters {
        resolution: 96,
        ..VHACDParameters::default()
    }
}

/// Bumped whenever the decomposition or the cache's layout changes: old entries are ignored.
const CACHE_VERSION: &str = "parta-convex 1";

fn cache_key(bytes: &[u8], scale: Vector, piece: usize) -> String {
    let p = vhacd_parameters();
    let mut hash = Sha256::new();
    hash.update(CACHE_VERSION.as_bytes());
    hash.update(bytes);
    hash.update((piece as u64).to_le_bytes());
    for v in scale.to_array() {
        hash.update(v.to_le_bytes());
    }
    hash.update(format!("{p:?}").as_bytes());
    hash.finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>()
}

fn encode_hulls(hulls: &[Vec<Vector>]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(CACHE_VERSION.as_bytes());
    out.push(b'\n');
    out.extend_from_slice(&(hulls.len() as u32).to_le_bytes());
    for hull in hulls {
        out.extend_from_slice(&(hull.len() as u32).to_le_bytes());
        for v in hull {
            for c in v.to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    out
}

fn decode_hulls(bytes: &[u8]) -> Option<Vec<Vec<Vector>>> {
    let mut rest = bytes
        .strip_prefix(CACHE_VERSION.as_bytes())?
        .strip_prefix(b"\n")?;
    let mut take = |n: usize| -> Option<&[u8]> {
        let (head, tail) = rest.split_at_checked(n)?;
        rest = tail;
        Some(head)
    };
    let u32_at = |b: &[u8]| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize;
    let f32_at = |b: &[u8]| f32::from_le_bytes(b.try_into().expect("4 bytes"));
    let count = u32_at(take(4)?);
    let mut hulls = Vec::with_capacity(count.min(4096));
    for _ in 0..count {
        let n = u32_at(take(4)?);
        let data = take(n.checked_mul(12)?)?;
        let hull: Vec<Vector> = data
            .chunks_exact(12)
            .map(|c| Vector::new(f32_at(&c[0..4]), f32_at(&c[4..8]), f32_at(&c[8..12])))
            .collect();
        if hull.iter().any(|v| !v.is_finite()) {
            return None;
        }
        hulls.push(hull);
    }
    rest.is_empty().then_some(hulls)
}

/// The convex pieces of a single mesh, from the cache or decomposed (and cached).
fn decomposed(mesh: &MeshRef, piece: &Piece, key: &str, cache: Option<&Path>) -> Vec<Vec<Vector>> {
    let file = cache.map(|dir| dir.join(format!("{key}.hulls")));
    if let Some(file) = &file
        && let Ok(bytes) = std::fs::read(file)
    {
        match decode_hulls(&bytes) {
            Some(hulls) if !hulls.is_empty() => return hulls,
            _ => tracing::warn!(
                file = %file.display(),
                "corrupt convex decomposition in the cache: decomposing again"
            ),
        }
    }
    let started = std::time::Instant::now();
    let hulls: Vec<Vec<Vector>> =
        VHACD::decompose(&vhacd_parameters(), &piece.vertices, &piece.triangles, true)
            .compute_exact_convex_hulls(&piece.vertices, &piece.triangles)
            .into_iter()
            .map(|(points, _)| points)
            .filter(|points| points.len() >= 4)
            .collect();
    tracing::info!(
        link = mesh.link,
        mesh = mesh.uri,
        triangles = piece.triangles.len(),
        pieces = hulls.len(),
        seconds = started.elapsed().as_secs_f64(),
        "convex decomposition"
    );
    if let Some(file) = &file {
        // Written aside and renamed: a reader never sees half a file, two writers race harmlessly.
        let tmp = file.with_extension(format!("tmp{}", std::process::id()));
        let written = file
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&tmp, encode_hulls(&hulls)))
            .and_then(|()| std::fs::rename(&tmp, file));
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            tracing::warn!(file = %file.display(), "convex decomposition not cached: {e}");
        }
    }
    hulls
}

/// Thinner than this in any direction, a piece has no volume to collide with, m.
const FLAT: f32 = 1e-4;

fn hull(mesh: &MeshRef, path: &Path, what: &str, points: &[Vector]) -> Result<SharedShape> {
    let (lo, hi) = points.iter().fold(
        (
            Vector::splat(f32::INFINITY),
            Vector::splat(f32::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let thin = (hi - lo).min_element() < FLAT;
    (!thin)
        .then(|| SharedShape::convex_hull(points))
        .flatten()
        .ok_or_else(|| {
            mesh.error(format!(
                "{}: {what} is flat or degenerate (no convex hull of its {} points)",
                path.display(),
                points.len()
            ))
        })
}

/// The collider shapes of the mesh `mesh` names (already [`resolve`]d to `path`), scaled by
/// `scale`, for a root link (`moving == false`: triangle meshes) or a moving one (convex).
pub(crate) fn shapes(
    mesh: &MeshRef,
    path: &Path,
    scale: Vector,
    moving: bool,
    cache: Option<&Path>,
) -> Result<Vec<SharedShape>> {
    // A file's metadata names its version: a rewritten mesh (another length or modification
    // time) is read again.
    let key = std::fs::metadata(path).ok().map(|m| MemoryKey {
        path: path.to_path_buf(),
        len: m.len(),
        modified: m.modified().ok(),
        scale: scale.to_array().map(f32::to_bits),
        moving,
        cache: cache.map(Path::to_path_buf),
    });
    if let Some(key) = &key
        && let Some(found) = MEMORY.lock().ok().and_then(|m| m.get(key).cloned())
    {
        return Ok(found);
    }
    let shapes = read_shapes(mesh, path, scale, moving, cache)?;
    if let (Some(key), Ok(mut memory)) = (key, MEMORY.lock()) {
        if memory.len() >= MEMORY_ENTRIES {
            memory.clear();
        }
        memory.insert(key, shapes.clone());
    }
    Ok(shapes)
}

/// What identifies a mesh file's shapes in [`MEMORY`].
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct MemoryKey {
    path: PathBuf,
    len: u64,
    modified: Option<std::time::SystemTime>,
    scale: [u32; 3],
    moving: bool,
    cache: Option<PathBuf>,
}

/// Mesh files' shapes already read by this process (shapes are shared, immutable): a world
/// built again from the same URDF (a trial of a collection, an episode of an evaluation) skips
/// reading, hulls and BVHs. Bounded by [`MEMORY_ENTRIES`] (emptied when full).
static MEMORY: std::sync::LazyLock<
    std::sync::Mutex<std::collections::HashMap<MemoryKey, Vec<SharedShape>>>,
> = std::sync::LazyLock::new(Default::default);

/// Mesh files kept in [`MEMORY`].
const MEMORY_ENTRIES: usize = 256;

/// Forgets the mesh shapes this process has read (the next load reads the files and the
/// decomposition cache again), e.g. to time a load as a new process would.
pub fn forget_loaded_meshes() {
    if let Ok(mut memory) = MEMORY.lock() {
        memory.clear();
    }
}

fn read_shapes(
    mesh: &MeshRef,
    path: &Path,
    scale: Vector,
    moving: bool,
    cache: Option<&Path>,
) -> Result<Vec<SharedShape>> {
    format_of(path).map_err(|reason| mesh.error(reason))?;
    let bytes = std::fs::read(path).map_err(|e| mesh.error(format!("{}: {e}", path.display())))?;
    let pieces = read_pieces(mesh, path, &bytes, scale)?;
    if !moving {
        return pieces
            .into_iter()
            .enumerate()
            .map(|(i, p)| {
                SharedShape::trimesh(p.vertices, p.triangles)
                    .map_err(|e| mesh.error(format!("{}: mesh {i}: {e}", path.display())))
            })
            .collect();
    }
    let mut shapes = Vec::new();
    let mut index = 0;
    for mesh_piece in &pieces {
        for part in connected(mesh_piece) {
            let what = format!("piece {index}");
            let whole = hull(mesh, path, &what, &part.vertices)?;
            if is_convex(&part, &whole) {
                shapes.push(whole);
            } else {
                let key = cache_key(&bytes, scale, index);
                let hulls = decomposed(mesh, &part, &key, cache);
                if hulls.is_empty() {
                    // V-HACD found no volume (an open, thin surface): its hull stands in.
                    shapes.push(whole);
                }
                for (i, h) in hulls.iter().enumerate() {
                    shapes.push(hull(
                        mesh,
                        path,
                        &format!("{what}, decomposed piece {i}"),
                        h,
                    )?);
                }
            }
            index += 1;
        }
    }
    Ok(shapes)
}

/// The connected pieces of a mesh, vertices welded by exact position.
fn connected(piece: &Piece) -> Vec<Piece> {
    let mut welded: std::collections::HashMap<[u32; 3], u32> = std::collections::HashMap::new();
    let mut vertices: Vec<Vector> = Vec::new();
    let remap: Vec<u32> = piece
        .vertices
        .iter()
        .map(|v| {
            *welded
                .entry(v.to_array().map(f32::to_bits))
                .or_insert_with(|| {
                    vertices.push(*v);
                    vertices.len() as u32 - 1
                })
        })
        .collect();
    let triangles: Vec<[u32; 3]> = piece
        .triangles
        .iter()
        .map(|t| t.map(|v| remap[v as usize]))
        .collect();
    // Union-find over the welded vertices.
    let mut parent: Vec<u32> = (0..vertices.len() as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for t in &triangles {
        let a = root(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = root(&mut parent, v);
            parent[b as usize] = a;
        }
    }
    let mut piece_of_root: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
    let mut parts: Vec<(Vec<u32>, Vec<[u32; 3]>)> = Vec::new();
    let mut local = vec![u32::MAX; vertices.len()];
    for t in &triangles {
        let r = root(&mut parent, t[0]);
        let at = *piece_of_root.entry(r).or_insert_with(|| {
            parts.push((Vec::new(), Vec::new()));
            parts.len() - 1
        });
        let (used, tris) = &mut parts[at];
        let tri = t.map(|v| {
            if local[v as usize] == u32::MAX {
                local[v as usize] = used.len() as u32;
                used.push(v);
            }
            local[v as usize]
        });
        tris.push(tri);
    }
    parts
        .into_iter()
        .map(|(used, triangles)| Piece {
            vertices: used.iter().map(|&v| vertices[v as usize]).collect(),
            triangles,
        })
        .collect()
}

/// Whether a closed piece fills its hull (volume within 2 %): then the hull is the piece.
fn is_convex(piece: &Piece, hull: &SharedShape) -> bool {
    let signed: f32 = piece
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| piece.vertices[v as usize]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum();
    let hull_volume = hull.mass_properties(1.0).mass();
    hull_volume > 0.0 && (signed.abs() - hull_volume).abs() <= 0.02 * hull_volume
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mesh_ref<'a>(urdf: &'a Path, uri: &'a str) -> MeshRef<'a> {
        MeshRef {
            urdf,
            link: "door",
            uri,
        }
    }

    #[test]
    fn hulls_survive_the_cache_round_trip_and_damage_is_refused() {
        let hulls = vec![
            vec![Vector::ZERO, Vector::X, Vector::Y, Vector::Z],
            vec![Vector::splat(0.5); 5],
        ];
        let bytes = encode_hulls(&hulls);
        assert_eq!(decode_hulls(&bytes), Some(hulls));
        assert_eq!(decode_hulls(&bytes[..bytes.len() - 1]), None, "truncated");
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(decode_hulls(&longer), None, "trailing bytes");
        assert_eq!(
            decode_hulls(b"parta-convex 0\n\0\0\0\0"),
            None,
            "another version"
        );
        let mut nan = bytes.clone();
        let at = CACHE_VERSION.len() + 1 + 8;
        nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(decode_hulls(&nan), None, "a non-finite point");
        let mut huge = bytes;
        let at = CACHE_VERSION.len() + 1;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(decode_hulls(&huge), None, "a count beyond the data");
    }

    #[test]
    fn the_cache_key_follows_the_bytes_and_the_scale() {
        let a = cache_key(b"v 0 0 0", Vector::ONE, 0);
        assert_eq!(a, cache_key(b"v 0 0 0", Vector::ONE, 0));
        assert_eq!(a.len(), 64);
        assert_ne!(a, cache_key(b"v 0 0 1", Vector::ONE, 0));
        assert_ne!(a, cache_key(b"v 0 0 0", Vector::new(1.0, 1.0, 2.0), 0));
        assert_ne!(a, cache_key(b"v 0 0 0", Vector::ONE, 1));
    }

    #[test]
    fn orientations_take_up_to_z_and_front_to_x() {
        let y_up = AssetOptions {
            up_axis: AssetAxis::PosY,
            front_axis: AssetAxis::PosZ,
            ..AssetOptions::default()
        };
        let r = y_up.orientation().unwrap();
        assert!((r * Vector::Y - Vector::Z).length() < 1e-6);
        assert!((r * Vector::Z - Vector::X).length() < 1e-6);
        assert!((r * Vector::X - Vector::Y).length() < 1e-6, "right-handed");
        let p = Vector::new(0.1, 0.2, 0.3);
        let as_authored = AssetOptions::default().orientation().unwrap();
        assert!((as_authored * p - p).length() < 1e-6);
        let err = AssetOptions {
            up_axis: AssetAxis::PosX,
            front_axis: AssetAxis::NegX,
            ..AssetOptions::default()
        }
        .orientation()
        .unwrap_err();
        assert!(err.contains("perpendicular"), "{err}");
    }

    #[test]
    fn the_environment_gives_the_package_path_and_the_cache() {
        use std::ffi::OsStr;
        let o = AssetOptions::from_variables(
            Some(OsStr::new("/opt/ros/share::/home/u/ws/src")),
            Some(OsStr::new("/var/cache")),
            Some(OsStr::new("/home/u")),
        );
        assert_eq!(
            o.package_path,
            [
                PathBuf::from("/opt/ros/share"),
                PathBuf::from("/home/u/ws/src")
            ],
            "empty entries dropped"
        );
        assert_eq!(
            o.decomposition_cache,
            Some(PathBuf::from("/var/cache/parta/convex"))
        );
        let o = AssetOptions::from_variables(None, Some(OsStr::new("rel")), Some(OsStr::new("/h")));
        assert!(o.package_path.is_empty());
        assert_eq!(
            o.decomposition_cache,
            Some(PathBuf::from("/h/.cache/parta/convex")),
            "a relative XDG_CACHE_HOME is ignored"
        );
        assert_eq!(
            AssetOptions::from_variables(None, None, None).decomposition_cache,
            None
        );
        assert_eq!(o.scale, 1.0);
        assert!(!o.place_on_floor);
    }

    #[test]
    fn formats_are_told_by_extension() {
        assert_eq!(format_of(Path::new("a/door.OBJ")), Ok(Format::Obj));
        assert_eq!(format_of(Path::new("door.stl")), Ok(Format::Stl));
        assert!(
            format_of(Path::new("door.dae"))
                .unwrap_err()
                .contains("COLLADA")
        );
        assert!(
            format_of(Path::new("door.ply"))
                .unwrap_err()
                .contains("\"ply\"")
        );
        assert!(format_of(Path::new("door")).unwrap_err().contains("(none)"));
    }

    #[test]
    fn uris_resolve_relative_absolute_file_and_package() {
        let root = std::env::temp_dir().join(format!("parta-mesh-resolve-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let pkg = root.join("ws/src/cabinet_description");
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        let mesh_file = pkg.join("meshes/door.obj");
        std::fs::write(&mesh_file, "v 0 0 0\n").unwrap();
        let urdf = pkg.join("urdf/cabinet.urdf");
        let abs = mesh_file.display().to_string();
        let file_uri = format!("file://{abs}");
        let cases = [
            ("../meshes/door.obj", vec![]),
            (abs.as_str(), vec![]),
            (file_uri.as_str(), vec![]),
            (
                "package://cabinet_description/meshes/door.obj",
                vec![root.join("ws/src")],
            ),
            (
                "package://cabinet_description/meshes/door.obj",
                vec![pkg.clone()],
            ),
            // Not on the path, but the URDF lies inside the package.
            (
                "package://cabinet_description/meshes/door.obj",
                vec![root.join("elsewhere")],
            ),
        ];
        for (uri, path) in cases {
            let found = resolve(&mesh_ref(&urdf, uri), &path).unwrap();
            assert_eq!(
                found.canonicalize().unwrap(),
                mesh_file.canonicalize().unwrap(),
                "{uri} with {path:?}"
            );
        }
        let elsewhere = root.join("other.urdf");
        let err = resolve(
            &mesh_ref(&elsewhere, "package://cabinet_description/meshes/door.obj"),
            &[root.join("nowhere")],
        )
        .unwrap_err()
        .to_string();
        for part in [
            "other.urdf",
            "link `door`",
            "package://cabinet_description/meshes/door.obj",
            "nowhere",
            PACKAGE_PATH_ENV,
        ] {
            assert!(err.contains(part), "{part}: {err}");
        }
        // The package's own directory on the path, for a URDF outside the package.
        let found = resolve(
            &mesh_ref(&elsewhere, "package://cabinet_description/meshes/door.obj"),
            std::slice::from_ref(&pkg),
        )
        .unwrap();
        assert_eq!(
            found.canonicalize().unwrap(),
            mesh_file.canonicalize().unwrap()
        );
        for bad in [
            "package://cabinet_description",
            "package://cabinet_description/",
            "package:///meshes/door.obj",
        ] {
            let err = resolve(&mesh_ref(&urdf, bad), &[root.join("ws/src")])
                .unwrap_err()
                .to_string();
            assert!(err.contains("package://NAME/PATH"), "{bad}: {err}");
        }
        let err = resolve(&mesh_ref(&urdf, "../meshes/drawer.stl"), &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("drawer.stl does not exist"), "{err}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
