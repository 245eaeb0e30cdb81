//! The crate's fixture cabinet ([`crate::urdf::fixture_cabinet_urdf`]) described with meshes,
//! laid out as PartNet-Mobility ships an object, for tests, benchmarks and the mesh launch
//! file (`launch/mesh-cabinet.toml`):
//!
//! ```text
//! mobility.urdf
//! semantics.txt                           link classes
//! textured_objs/base.obj                  the root, in centimetres (scale 0.01 in the URDF)
//! textured_objs/drawer.stl                binary STL, one box per piece
//! packages/cabinet_meshes/meshes/door.obj an OBJ object per piece, named by
//!                                         package://cabinet_meshes/meshes/door.obj
//! ```
//!
//! The door's mesh is found with `packages/` on the package path
//! ([`crate::AssetOptions::package_path`]).

use std::path::{Path, PathBuf};

use crate::error::{Result, WorldError};

/// An axis-aligned box: centre and size, m.
pub type Cuboid = ([f32; 3], [f32; 3]);

/// The fixture's boxes of `base`, `link_door` and `link_drawer`, each in its link's frame.
pub fn fixture_boxes() -> [Vec<Cuboid>; 3] {
    let (d, w, h, t) = (0.45f32, 0.6f32, 0.8f32, 0.018f32);
    [
        vec![
            ([-0.5 * d + 0.5 * t, 0.0, 0.5 * h], [t, w, h]),
            ([0.0, -0.5 * w + 0.5 * t, 0.5 * h], [d, t, h]),
            ([0.0, 0.5 * w - 0.5 * t, 0.5 * h], [d, t, h]),
            ([0.0, 0.0, 0.5 * t], [d, w - 2.0 * t, t]),
            ([0.0, 0.0, h - 0.5 * t], [d, w - 2.0 * t, t]),
            ([0.0, 0.0, 0.4], [d, w - 2.0 * t, t]),
        ],
        vec![
            ([0.01, 0.298, 0.0], [0.02, 0.592, 0.392]),
            ([0.0610, 0.548, 0.0], [0.012, 0.012, 0.14]),
            ([0.0375, 0.548, 0.063], [0.035, 0.01, 0.01]),
            ([0.0375, 0.548, -0.063], [0.035, 0.01, 0.01]),
        ],
        vec![
            ([0.01, 0.0, 0.0], [0.02, 0.592, 0.392]),
            ([-0.18, 0.0, -0.16], [0.36, 0.54, 0.01]),
            ([-0.18, 0.265, -0.05], [0.36, 0.01, 0.22]),
            ([-0.18, -0.265, -0.05], [0.36, 0.01, 0.22]),
            ([-0.355, 0.0, -0.05], [0.01, 0.52, 0.22]),
            ([0.0610, 0.0, 0.0], [0.012, 0.16, 0.012]),
            ([0.0375, 0.073, 0.0], [0.035, 0.01, 0.01]),
            ([0.0375, -0.073, 0.0], [0.035, 0.01, 0.01]),
        ],
    ]
}

/// A box's 8 corners (divided by `unit`) and 12 outward triangles (indices from `first`).
pub fn box_mesh((c, s): &Cuboid, unit: f32, first: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let corner = |i: u32| {
        let sign = |bit: u32| if i & bit == 0 { -0.5 } else { 0.5 };
        [
            (c[0] + sign(1) * s[0]) / unit,
            (c[1] + sign(2) * s[1]) / unit,
            (c[2] + sign(4) * s[2]) / unit,
        ]
    };
    let faces = [
        [0, 2, 6, 4], // -x
        [1, 5, 7, 3], // +x
        [0, 4, 5, 1], // -y
        [2, 3, 7, 6], // +y
        [0, 1, 3, 2], // -z
        [4, 6, 7, 5], // +z
    ];
    let triangles = faces
        .iter()
        .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
        .map(|t| t.map(|v| v + first))
        .collect();
    ((0..8).map(corner).collect(), triangles)
}

/// An OBJ file with one object per named group of boxes, lengths divided by `unit`.
pub fn obj(groups: &[(&str, Vec<Cuboid>)], unit: f32) -> String {
    let mut text = String::from("# parta mesh fixture\n");
    let mut first = 1; // OBJ indices start at 1
    for (name, boxes) in groups {
        text += &format!("o {name}\n");
        for b in boxes {
            let (vertices, triangles) = box_mesh(b, unit, first);
            for v in &vertices {
                text += &format!("v {} {} {}\n", v[0], v[1], v[2]);
            }
            for t in &triangles {
                text += &format!("f {} {} {}\n", t[0], t[1], t[2]);
            }
            first += vertices.len() as u32;
        }
    }
    text
}

/// A binary STL of triangles given by their corners.
pub fn stl(triangles: &[[[f32; 3]; 3]]) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(triangles.len() as u32).to_le_bytes());
    for t in triangles {
        let [a, b, c] = t.map(rapier3d::math::Vector::from_array);
        let n = (b - a).cross(c - a).normalize_or_zero();
        for v in [n, a, b, c] {
            for x in v.to_array() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

/// The triangles of `boxes`, by their corners.
pub fn box_triangles(boxes: &[Cuboid]) -> Vec<[[f32; 3]; 3]> {
    boxes
        .iter()
        .flat_map(|b| {
            let (vertices, faces) = box_mesh(b, 1.0, 0);
            faces
                .into_iter()
                .map(move |f| f.map(|i| vertices[i as usize]))
        })
        .collect()
}

/// The door's geometry element in the fixture's `mobility.urdf` (tests swap it for others).
pub const DOOR_GEOMETRY: &str = r#"<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://cabinet_meshes/meshes/door.obj"/></geometry></collision>"#;

/// The fixture's URDF: [`crate::urdf::fixture_cabinet_urdf`] with each link's boxes replaced
/// by its mesh.
pub fn mesh_fixture_urdf() -> String {
    let mut urdf = crate::urdf::fixture_cabinet_urdf().replace(
        "<robot name=\"fixture_cabinet\">",
        "<robot name=\"mesh_cabinet\">",
    );
    for (link, geometry) in [
        (
            "base",
            r#"<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/base.obj" scale="0.01 0.01 0.01"/></geometry></collision>"#,
        ),
        ("link_door", DOOR_GEOMETRY),
        (
            "link_drawer",
            r#"<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="textured_objs/drawer.stl"/></geometry></collision>"#,
        ),
    ] {
        let start = urdf
            .find(&format!("<link name=\"{link}\">"))
            .expect("a fixture link");
        let end = start + urdf[start..].find("</link>").expect("its end");
        let after_inertial = start + urdf[start..].find("</inertial>").expect("inertial") + 11;
        urdf.replace_range(after_inertial..end, &format!("\n    {geometry}\n  "));
    }
    urdf
}

/// The fixture's `semantics.txt`.
pub const SEMANTICS: &str =
    "link_door hinge door\nlink_drawer slider drawer\nbase static cabinet_body\n";

/// Writes the mesh fixture into `dir` (layout above); returns `mobility.urdf`'s path.
pub fn write_mesh_fixture(dir: impl AsRef<Path>) -> Result<PathBuf> {
    let dir = dir.as_ref();
    let [base, door, drawer] = fixture_boxes();
    let door_pieces = [
        ("panel", vec![door[0]]),
        ("bar", vec![door[1]]),
        ("stem_top", vec![door[2]]),
        ("stem_bottom", vec![door[3]]),
    ];
    let files: [(PathBuf, Vec<u8>); 5] = [
        (dir.join("mobility.urdf"), mesh_fixture_urdf().into_bytes()),
        (dir.join("semantics.txt"), SEMANTICS.as_bytes().to_vec()),
        (
            dir.join("textured_objs/base.obj"),
            obj(&[("body", base)], 0.01).into_bytes(),
        ),
        (
            dir.join("textured_objs/drawer.stl"),
            stl(&box_triangles(&drawer)),
        ),
        (
            dir.join("packages/cabinet_meshes/meshes/door.obj"),
            obj(&door_pieces, 1.0).into_bytes(),
        ),
    ];
    for (path, bytes) in files {
        let io = |source| WorldError::Io {
            path: path.clone(),
            source,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        std::fs::write(&path, bytes).map_err(io)?;
    }
    Ok(dir.join("mobility.urdf"))
}
