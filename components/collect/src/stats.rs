//! `dataset stats`: what a dataset holds, per category, per part class and per primitive.

use std::fmt;
use std::path::Path;

use parta_world::{Category, PartClass};

use crate::collect::{MANIFEST_FILE, Manifest};
use crate::error::Result;
use crate::shard::Shard;
use crate::trial::{Primitive, TrialStatus};

/// Sums over a group of sampled points.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Group {
    /// Scenes (only for categories).
    pub scenes: usize,
    /// Sampled points.
    pub samples: usize,
    /// Sum of point scores per primitive.
    pub score_sum: [f64; 2],
    /// Points with a score > 0 per primitive.
    pub positive: [usize; 2],
}

impl Group {
    /// Mean point score (success ratio) per primitive.
    pub fn mean_score(&self) -> [f64; 2] {
        let n = self.samples.max(1) as f64;
        [self.score_sum[0] / n, self.score_sum[1] / n]
    }

    /// Fraction of points with some successful direction, per primitive.
    pub fn positive_fraction(&self) -> [f64; 2] {
        let n = self.samples.max(1) as f64;
        [self.positive[0] as f64 / n, self.positive[1] as f64 / n]
    }
}

/// The summary of a dataset.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DatasetStats {
    /// Scenes present (in the shards read).
    pub scenes: usize,
    /// Scenes the manifest lists.
    pub scenes_planned: usize,
    /// Cloud points.
    pub points: usize,
    /// Instances.
    pub instances: usize,
    /// All samples.
    pub total: Group,
    /// Per category, in [`Category::ALL`] order.
    pub categories: Vec<(Category, Group)>,
    /// Per part class of the sampled point's part, in [`PartClass::ALL`] order (empty ones
    /// left out).
    pub classes: Vec<(PartClass, Group)>,
    /// Trials per primitive and status (`[primitive][status]`, [`TrialStatus::ALL`] order).
    pub status: [[usize; 7]; 2],
}

/// Reads a dataset's manifest and every shard it lists, and sums them up.
pub fn dataset_stats(dir: &Path) -> Result<DatasetStats> {
    let manifest = Manifest::read(&dir.join(MANIFEST_FILE))?;
    let mut st = DatasetStats {
        scenes_planned: manifest.scenes.len(),
        categories: Category::ALL
            .iter()
            .map(|c| (*c, Group::default()))
            .collect(),
        classes: PartClass::ALL
            .iter()
            .map(|c| (*c, Group::default()))
            .collect(),
        ..Default::default()
    };
    for entry in &manifest.shards {
        let shard = Shard::read(&dir.join(&entry.file))?;
        add_shard(&mut st, &shard);
    }
    st.classes.retain(|(_, g)| g.samples > 0);
    Ok(st)
}

fn add(g: &mut Group, score: [f32; 2]) {
    g.samples += 1;
    for (p, s) in score.iter().enumerate() {
        g.score_sum[p] += *s as f64;
        if *s > 0.0 {
            g.positive[p] += 1;
        }
    }
}

fn add_shard(st: &mut DatasetStats, sh: &Shard) {
    let d = sh.directions.max(1);
    st.scenes += sh.scene_count();
    st.points += sh.point_count();
    st.instances += sh.instance_part_id.len();
    for s in 0..sh.scene_count() {
        let cat = sh.scene_category[s] as usize;
        if let Some((_, g)) = st.categories.get_mut(cat) {
            g.scenes += 1;
        }
        let inst0 = sh.instance_offsets[s] as usize;
        for k in Shard::range(&sh.sample_offsets, s) {
            let score = [sh.sample_score[2 * k], sh.sample_score[2 * k + 1]];
            add(&mut st.total, score);
            if let Some((_, g)) = st.categories.get_mut(cat) {
                add(g, score);
            }
            let inst = sh.sample_instance[k];
            let class = if inst >= 0 {
                sh.instance_class
                    .get(inst0 + inst as usize)
                    .copied()
                    .unwrap_or(0)
            } else {
                0
            };
            if let Some((_, g)) = st.classes.get_mut(class as usize) {
                add(g, score);
            }
        }
    }
    for (i, s) in sh.trial_status.iter().enumerate() {
        let p = (i / d) % 2;
        if let Some(c) = st.status[p].get_mut(*s as usize) {
            *c += 1;
        }
    }
}

fn category_name(c: Category) -> String {
    serde_json::to_value(c)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| format!("{c:?}"))
}

impl fmt::Display for DatasetStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "scenes {} of {} | cloud points {} | instances {} | sampled points {}",
            self.scenes, self.scenes_planned, self.points, self.instances, self.total.samples
        )?;
        let header = |f: &mut fmt::Formatter<'_>, what: &str| {
            writeln!(
                f,
                "{what:<22} {:>6} {:>8} {:>10} {:>10} {:>10} {:>10}",
                "scenes", "points", "pull mean", "pull >0", "push mean", "push >0"
            )
        };
        let row = |f: &mut fmt::Formatter<'_>, name: &str, scenes: String, g: &Group| {
            let m = g.mean_score();
            let p = g.positive_fraction();
            writeln!(
                f,
                "{name:<22} {scenes:>6} {:>8} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                g.samples, m[0], p[0], m[1], p[1]
            )
        };
        writeln!(f)?;
        header(f, "category")?;
        for (c, g) in &self.categories {
            row(f, &category_name(*c), g.scenes.to_string(), g)?;
        }
        row(f, "all", self.scenes.to_string(), &self.total)?;
        writeln!(f)?;
        header(f, "part class")?;
        for (c, g) in &self.classes {
            row(f, c.gapartnet_name(), "-".into(), g)?;
        }
        writeln!(f)?;
        write!(f, "{:<10} {:>9} {:>9}", "primitive", "trials", "success")?;
        for s in TrialStatus::ALL.iter().skip(1) {
            let name = serde_json::to_value(s)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default();
            write!(f, " {name:>11}")?;
        }
        writeln!(f)?;
        for p in Primitive::ALL {
            let counts = &self.status[p as usize];
            let total: usize = counts.iter().sum();
            write!(
                f,
                "{:<10} {total:>9} {:>8.1}%",
                p.name(),
                100.0 * counts[0] as f64 / total.max(1) as f64
            )?;
            for c in counts.iter().skip(1) {
                write!(f, " {c:>11}")?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}
