//! `parta bench mesh`: what a mesh asset costs against its primitive twin — loading (cold: the
//! convex decomposition; warm: from the cache), an 800×800 render, and a physics step with the
//! gripper pressing on the decomposed door.
//!
//! The asset is the crate's fixture cabinet (`parta_world::urdf::fixture_cabinet_urdf`) with
//! every box tessellated into a grid of triangles, the door panel recessed in its middle (so it
//! is concave and decomposed with V-HACD), written as OBJ files in a scratch directory.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use parta_world::{
    AssetOptions, Camera, DepthFrame, Intrinsics, Pose, Rotation, Vector, World, WorldConfig,
    look_at,
};

/// `parta bench mesh`.
#[derive(clap::Args, Debug)]
pub struct MeshBenchArgs {
    /// Triangles of the whole asset, about.
    #[arg(long, default_value_t = 100_000)]
    triangles: usize,
    /// Renders and warm loads to take the median of.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Physics steps timed per world.
    #[arg(long, default_value_t = 600)]
    steps: usize,
}

use parta_world::mesh_fixture::{Cuboid, fixture_boxes};

/// Welded vertices and outward triangles of boxes whose faces are `n` × `n` grids; `dent`
/// pushes the `+x` face of the first box in by up to that much (m) in its middle.
#[derive(Default)]
struct Tessellated {
    vertices: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
}

impl Tessellated {
    fn add_box(&mut self, (c, s): Cuboid, n: u32, dent: f32) {
        let mut index: HashMap<[u32; 3], u32> = HashMap::new();
        let at = |l: [u32; 3]| {
            let mut p = [0.0f32; 3];
            for a in 0..3 {
                p[a] = c[a] - 0.5 * s[a] + s[a] * l[a] as f32 / n as f32;
            }
            if dent > 0.0 && l[0] == n {
                // A smooth recess over the middle of the face, zero at its rim.
                let bump = |t: f32| (std::f32::consts::PI * t).sin().powi(2);
                p[0] -= dent * bump(l[1] as f32 / n as f32) * bump(l[2] as f32 / n as f32);
            }
            p
        };
        for axis in 0..3 {
            let (b, c2) = ((axis + 1) % 3, (axis + 2) % 3);
            for side in [0, n] {
                for u in 0..n {
                    for v in 0..n {
                        let corner = |du: u32, dv: u32| {
                            let mut l = [0u32; 3];
                            l[axis] = side;
                            l[b] = u + du;
                            l[c2] = v + dv;
                            l
                        };
                        let mut quad = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                        if side == 0 {
                            quad.reverse();
                        }
                        let ids = quad.map(|l| {
                            *index.entry(l).or_insert_with(|| {
                                self.vertices.push(at(l));
                                self.vertices.len() as u32 - 1
                            })
                        });
                        self.triangles.push([ids[0], ids[1], ids[2]]);
                        self.triangles.push([ids[0], ids[2], ids[3]]);
                    }
                }
            }
        }
    }

    fn obj(&self) -> String {
        let mut text = String::with_capacity(self.triangles.len() * 40);
        for v in &self.vertices {
            text += &format!("v {} {} {}\n", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            text += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        text
    }
}

/// Writes the tessellated fixture into `dir`; returns its URDF and triangle count.
fn write_asset(dir: &Path, triangles: usize) -> anyhow::Result<(PathBuf, usize)> {
    let boxes = fixture_boxes();
    let count: usize = boxes.iter().map(Vec::len).sum();
    let n = ((triangles as f64 / (12.0 * count as f64)).sqrt().round() as u32).max(1);
    let mut total = 0;
    for (name, link) in ["base", "door", "drawer"].iter().zip(&boxes) {
        let mut mesh = Tessellated::default();
        for (i, b) in link.iter().enumerate() {
            // The door panel's recess: 8 mm of its 20 mm.
            let dent = if *name == "door" && i == 0 {
                0.008
            } else {
                0.0
            };
            mesh.add_box(*b, n, dent);
        }
        total += mesh.triangles.len();
        std::fs::write(dir.join(format!("{name}.obj")), mesh.obj())?;
    }
    let mut urdf = parta_world::urdf::fixture_cabinet_urdf();
    // Each link's boxes become its mesh.
    for (link, name) in [
        ("base", "base"),
        ("link_door", "door"),
        ("link_drawer", "drawer"),
    ] {
        let start = urdf
            .find(&format!("<link name=\"{link}\">"))
            .context("fixture link")?;
        let end = start + urdf[start..].find("</link>").context("fixture link end")?;
        let inertial_end = start + urdf[start..].find("</inertial>").context("inertial")? + 11;
        urdf.replace_range(
            inertial_end..end,
            &format!(
                "\n    <collision><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/><geometry><mesh filename=\"{name}.obj\"/></geometry></collision>\n  "
            ),
        );
    }
    let path = dir.join("cabinet.urdf");
    std::fs::write(&path, urdf)?;
    std::fs::write(
        dir.join("link_annotation_gapartnet.json"),
        parta_world::urdf::fixture_cabinet_annotation(),
    )?;
    Ok((path, total))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn render_ms(world: &World, repeats: usize) -> f64 {
    // The graph's camera: 800 × 800, about 60°.
    let k = Intrinsics::default();
    let mut camera = Camera::new(
        k,
        look_at(
            Vector::new(1.6, 0.4, 1.0),
            Vector::new(0.0, 0.0, 0.4),
            Vector::Z,
        ),
    );
    camera.include_gripper = false;
    let mut frame = DepthFrame::new(&k);
    camera.render(world, &mut frame);
    median(
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                camera.render(world, &mut frame);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

/// Mean physics step with the closed fingers pressing on the door panel, ms.
fn press_ms(world: &mut World, steps: usize) -> f64 {
    // Gripper x along world z, fingers closing along y, approaching along -x.
    let rot = Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2);
    // In front of the door's middle (its panel spans y from -0.298 to 0.294 at z 0.6).
    let start = Pose::from_parts(Vector::new(0.33, 0.0, 0.6), rot);
    world.reset_gripper(start, 0.0);
    let t = Instant::now();
    for i in 0..steps {
        let push = 0.1 * (i as f32 / steps as f32).min(0.5);
        let mut target = start;
        target.translation.x -= push;
        world.set_gripper_target(target, 0.0);
        world.step();
    }
    t.elapsed().as_secs_f64() * 1e3 / steps as f64
}

/// `parta bench mesh`.
pub fn run(args: MeshBenchArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.repeats > 0, "--repeats must be at least 1");
    anyhow::ensure!(args.steps > 0, "--steps must be at least 1");
    let dir = std::env::temp_dir().join(format!("parta-bench-mesh-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let (urdf, triangles) = write_asset(&dir, args.triangles)?;
    let primitive_urdf = parta_world::urdf::write_fixture(dir.join("primitive"))?;
    let assets = AssetOptions {
        package_path: vec![],
        decomposition_cache: Some(dir.join("cache")),
        ..AssetOptions::default()
    };
    let load = |path: &Path, assets: &AssetOptions| -> anyhow::Result<(World, f64)> {
        let t = Instant::now();
        let world = World::from_urdf_with(path, WorldConfig::default(), assets)?;
        Ok((world, t.elapsed().as_secs_f64() * 1e3))
    };
    let (_, cold_ms) = load(&urdf, &assets)?;
    // As a new process loads it: from the files and the decomposition cache.
    let mut warm = Vec::new();
    for _ in 0..args.repeats {
        parta_world::mesh::forget_loaded_meshes();
        warm.push(load(&urdf, &assets)?.1);
    }
    let warm_ms = median(warm);
    // Again in the same process (a collection's trials): the shapes it has read are shared.
    let mut again = Vec::new();
    for _ in 0..args.repeats {
        again.push(load(&urdf, &assets)?.1);
    }
    let again_ms = median(again);
    let (mut mesh_world, _) = load(&urdf, &assets)?;
    let (mut primitive, primitive_ms) = load(&primitive_urdf, &AssetOptions::default())?;
    let colliders = |w: &World| w.physics().colliders.len();
    let render = (
        render_ms(&mesh_world, args.repeats),
        render_ms(&primitive, args.repeats),
    );
    let press = (
        press_ms(&mut mesh_world, args.steps),
        press_ms(&mut primitive, args.steps),
    );
    println!(
        "asset: the fixture cabinet tessellated, {triangles} triangles; {} colliders (primitive twin: {})",
        colliders(&mesh_world),
        colliders(&primitive)
    );
    println!(
        "{:<34} {:>12} {:>14} {:>8}",
        "", "mesh", "primitives", "ratio"
    );
    println!(
        "{:<34} {:>12.1} {:>14.1} {:>8}",
        "load, cold cache (decompose), ms", cold_ms, primitive_ms, "-"
    );
    println!(
        "{:<34} {:>12.1} {:>14.1} {:>8.2}",
        "load, warm cache, ms",
        warm_ms,
        primitive_ms,
        warm_ms / primitive_ms
    );
    println!(
        "{:<34} {:>12.1} {:>14.1} {:>8.2}",
        "load again, same process, ms",
        again_ms,
        primitive_ms,
        again_ms / primitive_ms
    );
    println!(
        "{:<34} {:>12.1} {:>14.1} {:>8.2}",
        "render 800×800, ms (median)",
        render.0,
        render.1,
        render.0 / render.1
    );
    println!(
        "{:<34} {:>12.3} {:>14.3} {:>8.2}",
        "physics step, pressing the door, ms",
        press.0,
        press.1,
        press.0 / press.1
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(ExitCode::SUCCESS)
}
