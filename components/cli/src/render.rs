//! `parta render`: what the sim's camera sees for a given object and viewpoint, as files.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use parta_sim::{Scene, SimSettings};
use parta_world::DepthFrame;

/// Arguments of `parta render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Sim settings (TOML, the same keys as the sim node's `[node.settings]`).
    #[arg(long)]
    settings: Option<PathBuf>,
    /// Object category (overrides the settings), e.g. `microwave`.
    #[arg(long)]
    category: Option<String>,
    /// Object split: `train` or `test`.
    #[arg(long)]
    split: Option<String>,
    /// Object seed.
    #[arg(long)]
    object_seed: Option<u64>,
    /// An object spec file (JSON) instead of a generated object.
    #[arg(long)]
    spec: Option<PathBuf>,
    /// A URDF instead of a generated object (primitives, OBJ and STL meshes).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// A directory `package://NAME/...` mesh URIs resolve against (repeatable; before
    /// `ROS_PACKAGE_PATH`).
    #[arg(long)]
    package_path: Vec<PathBuf>,
    /// Seed of the camera viewpoint.
    #[arg(long)]
    view_seed: Option<u64>,
    /// Image width, pixels.
    #[arg(long)]
    width: Option<u32>,
    /// Image height, pixels.
    #[arg(long)]
    height: Option<u32>,
    /// Output directory: depth.png (16-bit, mm), labels.png, cloud.ply (the sensor's cloud,
    /// world frame, coloured by part), object.json.
    #[arg(long, default_value = "render")]
    out: PathBuf,
}

fn parse_enum<T: serde::de::DeserializeOwned>(flag: &str, value: &str) -> anyhow::Result<T> {
    toml::Value::String(value.to_owned())
        .try_into()
        .map_err(|e| anyhow::anyhow!("--{flag} {value:?}: {e}"))
}

/// Builds the settings from the file and flags.
fn settings(args: &RenderArgs) -> anyhow::Result<SimSettings> {
    let mut settings: SimSettings = match &args.settings {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => SimSettings::default(),
    };
    if let Some(category) = &args.category {
        settings.object.category = parse_enum("category", category)?;
    }
    if let Some(split) = &args.split {
        settings.object.split = parse_enum("split", split)?;
    }
    if let Some(seed) = args.object_seed {
        settings.object.seed = seed;
    }
    if args.spec.is_some() {
        settings.object.spec_file = args.spec.clone();
    }
    if args.urdf.is_some() {
        settings.object.urdf_file = args.urdf.clone();
    }
    settings.object.package_path = args.package_path.clone();
    if let Some(seed) = args.view_seed {
        settings.seed = seed;
    }
    if let Some(width) = args.width {
        settings.camera.width = width;
    }
    if let Some(height) = args.height {
        settings.camera.height = height;
    }
    Ok(settings)
}

/// A distinct colour per part id (0 = black).
fn label_colour(id: u16) -> [u8; 3] {
    if id == 0 {
        return [0, 0, 0];
    }
    let h = (id as u32).wrapping_mul(2_654_435_761);
    [
        (h >> 24) as u8 | 0x40,
        (h >> 16) as u8 | 0x40,
        (h >> 8) as u8 | 0x40,
    ]
}

pub fn run(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let settings = settings(&args)?;
    let scene = Scene::build(&settings)?;
    let k = scene.camera.intrinsics;
    let mut frame = DepthFrame::new(&k);
    let started = std::time::Instant::now();
    scene.camera.render(&scene.world, &mut frame);
    let render_ms = started.elapsed().as_secs_f64() * 1e3;

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let depth_mm: Vec<u16> = frame
        .depth
        .iter()
        .map(|&d| (d * 1000.0).round().clamp(0.0, u16::MAX as f32) as u16)
        .collect();
    let depth_path = args.out.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(k.width, k.height, depth_mm)
        .context("depth image size")?
        .save(&depth_path)
        .with_context(|| format!("writing {}", depth_path.display()))?;
    let label_rgb: Vec<u8> = frame
        .labels
        .iter()
        .flat_map(|&id| label_colour(id))
        .collect();
    let labels_path = args.out.join("labels.png");
    image::RgbImage::from_raw(k.width, k.height, label_rgb)
        .context("label image size")?
        .save(&labels_path)
        .with_context(|| format!("writing {}", labels_path.display()))?;
    if let Some(spec) = &scene.spec {
        spec.save(args.out.join("object.json"))?;
    }
    let mut sensor = parta_sensor::Sensor::new(parta_sensor::SensorConfig::default())?;
    let mut cloud = Vec::new();
    let header = parta_sim::depth_header(&scene.camera, 0);
    let labels = parta_sensor::LabelImage {
        width: k.width,
        height: k.height,
        ids: &frame.labels,
    };
    sensor.process(&header, &frame.depth, Some(labels), &mut cloud)?;
    let ply_path = args.out.join("cloud.ply");
    write_ply(&ply_path, &cloud).with_context(|| format!("writing {}", ply_path.display()))?;

    let hit = frame.depth.iter().filter(|&&d| d > 0.0).count();
    let mut visible: Vec<u16> = frame.labels.iter().copied().filter(|&l| l != 0).collect();
    visible.sort_unstable();
    visible.dedup();
    println!(
        "{}: {}x{} rendered in {render_ms:.1} ms, {hit} pixels hit, parts visible: {visible:?}",
        scene.object_name, k.width, k.height
    );
    println!(
        "wrote {}, {} and {} ({} points)",
        depth_path.display(),
        labels_path.display(),
        ply_path.display(),
        cloud.len()
    );
    Ok(ExitCode::SUCCESS)
}

/// ASCII PLY: position, normal, part colour and label per point.
fn write_ply(path: &std::path::Path, cloud: &[parta_schemas::CloudPoint]) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        out,
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nproperty ushort label\n\
         end_header",
        cloud.len()
    )?;
    for p in cloud {
        let [r, g, b] = label_colour(p.label);
        let [x, y, z] = p.position;
        let [nx, ny, nz] = p.normal;
        writeln!(out, "{x} {y} {z} {nx} {ny} {nz} {r} {g} {b} {}", p.label)?;
    }
    out.flush()
}
