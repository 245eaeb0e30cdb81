//! Entry points of `parta collect`, `parta dataset stats|show` and `parta bench collect`.
//!
//! Each is a clap `Args` struct and a `run_*` function, for the `parta` binary to wire in.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::bench::{BenchConfig, bench_collect};
use crate::collect::{CollectConfig, Preset, RunOptions, collect};
use crate::show::show_scene;
use crate::stats::dataset_stats;

/// `parta collect`: trial-and-error interaction data into a dataset directory.
#[derive(Debug, Clone, Args)]
pub struct CollectArgs {
    /// Dataset directory (created; an existing run with the same parameters is resumed).
    #[arg(long)]
    pub out: PathBuf,
    /// Parameter set; the options below override it.
    #[arg(long, value_enum, default_value = "small")]
    pub preset: Preset,
    /// Seed of everything.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of scenes.
    #[arg(long)]
    pub scenes: Option<usize>,
    /// Interaction points per scene.
    #[arg(long)]
    pub points: Option<usize>,
    /// Directions per point and primitive.
    #[arg(long)]
    pub directions: Option<usize>,
    /// Scenes per shard.
    #[arg(long)]
    pub shard_size: Option<usize>,
    /// τ of the part score.
    #[arg(long)]
    pub tau: Option<f32>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Objects of this split (test: held-out shapes and handle styles, for evaluation).
    #[arg(long, value_enum)]
    pub split: Option<SplitArg>,
    /// Collect on these URDFs instead of generated objects: files, or directories searched
    /// for `*.urdf` below them (a PartNet-Mobility download: one `mobility.urdf` per
    /// object). Scene i takes file i mod n, with its doors, drawers and lids drawn ajar as
    /// the generator draws them, seen from a drawn viewpoint.
    #[arg(long, value_name = "PATH", num_args = 1..)]
    pub urdf: Vec<PathBuf>,
    /// Directories `package://NAME/...` URIs resolve against (then `ROS_PACKAGE_PATH`).
    #[arg(long, value_name = "DIR")]
    pub package_path: Vec<PathBuf>,
    /// The URDFs' up axis (`+y` for y-up assets).
    #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
    pub up_axis: Option<parta_world::AssetAxis>,
    /// The URDFs' front axis (where their doors open to).
    #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
    pub front_axis: Option<parta_world::AssetAxis>,
    /// The URDFs' uniform scale (0.01 for assets in centimetres).
    #[arg(long)]
    pub scale: Option<f32>,
    /// Stand each URDF's bounding box on the floor, centred on the object origin.
    #[arg(long)]
    pub place_on_floor: bool,
    /// Where each scene's doors, drawers and lids stand, as fractions of their range, drawn
    /// per joint: `LOW,HIGH` (default 0,0.3, closed to ajar; `0,1` adds open parts, which a
    /// policy sees once it has opened one).
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_interval)]
    pub initial_open: Option<[f32; 2]>,
    /// Stop after writing this many shards (resume later with the same command).
    #[arg(long)]
    pub max_shards: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

impl CollectArgs {
    /// The dataset parameters these arguments describe.
    pub fn config(&self) -> CollectConfig {
        let mut c = CollectConfig::preset(self.preset);
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.scenes {
            c.scenes = v;
        }
        if let Some(v) = self.points {
            c.points_per_scene = v;
        }
        if let Some(v) = self.directions {
            c.directions = v;
        }
        if let Some(v) = self.shard_size {
            c.shard_size = v;
        }
        if let Some(v) = self.tau {
            c.part_score_threshold = v;
        }
        if let Some(v) = self.split {
            c.split = v.into();
        }
        let object = &mut c.sim.object;
        object.package_path = self.package_path.clone();
        if let Some(v) = self.up_axis {
            object.up_axis = v;
        }
        if let Some(v) = self.front_axis {
            object.front_axis = v;
        }
        if let Some(v) = self.scale {
            object.scale = v;
        }
        object.place_on_floor |= self.place_on_floor;
        if let Some(interval) = self.initial_open {
            object.initial_open = interval;
        }
        c
    }
}

/// `LOW,HIGH` as two numbers (their range is checked with the other sim settings).
fn parse_interval(text: &str) -> Result<[f32; 2], String> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    let [lo, hi] = values[..] else {
        return Err(format!("`{text}`: give two numbers, LOW,HIGH"));
    };
    let number = |v: &str| v.parse::<f32>().map_err(|e| format!("`{v}`: {e}"));
    Ok([number(lo)?, number(hi)?])
}

/// A dataset split on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// Training objects.
    Train,
    /// Test objects.
    Test,
}

impl From<SplitArg> for parta_world::Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Train => parta_world::Split::Train,
            SplitArg::Test => parta_world::Split::Test,
        }
    }
}

/// Runs `parta collect`.
pub fn run_collect(args: &CollectArgs) -> anyhow::Result<ExitCode> {
    let mut config = args.config();
    if !args.urdf.is_empty() {
        config.urdf = crate::scene::urdf_files(&args.urdf)?;
        // Relative package directories would resolve against wherever a resumed run starts.
        for dir in &mut config.sim.object.package_path {
            *dir = std::path::absolute(&*dir)?;
        }
        eprintln!("collecting on {} URDF files", config.urdf.len());
    }
    let options = RunOptions {
        threads: args.threads,
        max_shards: args.max_shards,
        progress: !args.no_progress,
    };
    let s = collect(&args.out, &config, &options)?;
    println!(
        "{}: {} shards written, {} kept, {} trials in {:.1} s ({:.0} trials/s){}",
        args.out.display(),
        s.shards_written,
        s.shards_skipped,
        s.trials,
        s.seconds,
        s.trials as f64 / s.seconds.max(1e-9),
        if s.complete {
            ", complete"
        } else {
            ", incomplete: run again to resume"
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// `parta dataset`: inspect a collected dataset.
#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: DatasetCommand,
}

/// Subcommands of `parta dataset`.
#[derive(Debug, Clone, Subcommand)]
pub enum DatasetCommand {
    /// Points, success ratios per category, part class and primitive.
    Stats {
        /// Dataset directory.
        dir: PathBuf,
    },
    /// Where the cameras stand and look, seen from each cloud, and how far the clouds' mean
    /// normals stray from the camera's bearing as the joints open (degrees).
    Views {
        /// Dataset directory.
        dir: PathBuf,
    },
    /// One scene's labels as PNG (affordance over the depth image, segmentation) and PLY.
    Show {
        /// Dataset directory.
        dir: PathBuf,
        /// Global scene index.
        #[arg(long)]
        scene: usize,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Runs `parta dataset ...`.
pub fn run_dataset(args: &DatasetArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        DatasetCommand::Stats { dir } => {
            print!("{}", dataset_stats(dir)?);
        }
        DatasetCommand::Views { dir } => {
            print!("{}", crate::views::dataset_views(dir)?);
        }
        DatasetCommand::Show { dir, scene, out } => {
            for f in show_scene(dir, *scene, out)? {
                println!("{}", f.display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `parta bench collect`: trial throughput and its scaling.
#[derive(Debug, Clone, Args)]
pub struct BenchCollectArgs {
    /// Trials per throughput case.
    #[arg(long, default_value_t = 400)]
    pub trials: usize,
    /// Threads of the parallel case (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Parameter set whose camera, sensor and trial settings are used.
    #[arg(long, value_enum, default_value = "small")]
    pub preset: Preset,
}

/// Runs `parta bench collect` and prints a Markdown table.
pub fn run_bench_collect(args: &BenchCollectArgs) -> anyhow::Result<ExitCode> {
    let report = bench_collect(&BenchConfig {
        collect: CollectConfig::preset(args.preset),
        trials: args.trials,
        threads: args.threads,
    })?;
    print!("{report}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Command {
        #[command(flatten)]
        args: CollectArgs,
    }

    #[test]
    fn initial_open_is_two_fractions() {
        let parse = |extra: &[&str]| {
            Command::try_parse_from(["collect", "--out", "d"].iter().chain(extra))
                .map(|c| c.args.config().sim.object.initial_open)
        };
        assert_eq!(parse(&[]).expect("default"), [0.0, 0.3]);
        assert_eq!(
            parse(&["--initial-open", "0,0.8"]).expect("interval"),
            [0.0, 0.8]
        );
        for bad in ["0.8", "0,x", "0,0.5,1"] {
            assert!(parse(&["--initial-open", bad]).is_err(), "{bad}");
        }
    }
}
