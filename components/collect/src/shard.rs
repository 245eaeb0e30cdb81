//! Shards: the labelled scenes of a dataset, a few at a time, as safetensors files.
//!
//! A shard holds `S` scenes with `N` cloud points, `I` instances and `P` sampled interaction
//! points in total, `D` directions per point and 2 primitives (index 0 = pull, 1 = push).
//! Ragged per-scene data are concatenated; `*_offsets` (length `S + 1`, from 0) delimit scene
//! `s` as rows `offsets[s]..offsets[s+1]`. All tensors are little-endian, row-major; frames are
//! the world frame unless the name says `part` (the part's canonical frame).
//!
//! | tensor | dtype | shape | content |
//! |---|---|---|---|
//! | `scene_index` | I64 | `[S]` | global scene index (into the manifest's `scenes`) |
//! | `scene_category` | U8 | `[S]` | object category, index in `Category::ALL` |
//! | `camera_pose` | F32 | `[S, 7]` | world-from-camera `tx ty tz qx qy qz qw` (m; OpenCV camera) |
//! | `point_offsets` | I64 | `[S+1]` | cloud rows per scene |
//! | `points` | F32 | `[N, 3]` | sensed cloud positions (m) |
//! | `normals` | F32 | `[N, 3]` | unit normals toward the camera |
//! | `part_id` | U16 | `[N]` | part id from the sim's labels (0 = none, 65535 = gripper) |
//! | `class` | U8 | `[N]` | `PartClass` wire value (0 = other/background) |
//! | `instance` | I16 | `[N]` | scene-local instance index, −1 = none |
//! | `npcs` | F32 | `[N, 3]` | point in its part's NPCS (0 without instance) |
//! | `instance_offsets` | I64 | `[S+1]` | instance rows per scene |
//! | `instance_part_id` | U16 | `[I]` | part id |
//! | `instance_class` | U8 | `[I]` | `PartClass` wire value |
//! | `instance_rotation` | F32 | `[I, 3, 3]` | world-from-part rotation, row-major (columns = canonical axes) |
//! | `instance_translation` | F32 | `[I, 3]` | world position of the canonical frame's origin (m) |
//! | `instance_scale` | F32 | `[I]` | NPCS scale (m): `world = scale · R · npcs + t` |
//! | `instance_joint_kind` | U8 | `[I]` | 0 fixed, 1 revolute, 2 prismatic |
//! | `instance_joint_position` | F32 | `[I]` | joint position in the scene (m or rad) |
//! | `instance_part_score` | F32 | `[I, 2]` | part score per primitive (truncated mean above τ) |
//! | `instance_sample_count` | I32 | `[I]` | sampled points on the instance |
//! | `sample_offsets` | I64 | `[S+1]` | sample rows per scene |
//! | `sample_point` | I64 | `[P]` | scene-local cloud row of the sampled point |
//! | `sample_instance` | I16 | `[P]` | scene-local instance of the point |
//! | `sample_score` | F32 | `[P, 2]` | success ratio over directions, per primitive |
//! | `sample_best_dir` | F32 | `[P, 2, 3]` | best direction (unit; 0 if none succeeded) |
//! | `sample_best_dir_part` | F32 | `[P, 2, 3]` | the same in the part's canonical frame |
//! | `trial_dir` | F32 | `[P, 2, D, 3]` | every tried direction (the scheme of `directions`) |
//! | `trial_status` | U8 | `[P, 2, D]` | `TrialStatus` (0 = success) |
//! | `trial_travel` | F32 | `[P, 2, D]` | joint travel toward open at the end (m or rad) |
//!
//! The header's `__metadata__` holds one key, `format`, = [`SHARD_FORMAT`].

use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::error::{CollectError, Result, format_err, io_err};

/// The `format` metadata value of every shard of this layout.
pub const SHARD_FORMAT: &str = "parta-collect-shard/1";

/// A shard in memory: flat row-major buffers, shapes as in the module docs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Shard {
    /// Directions per point (`D`).
    pub directions: usize,
    /// `scene_index`.
    pub scene_index: Vec<i64>,
    /// `scene_category`.
    pub scene_category: Vec<u8>,
    /// `camera_pose`, 7 per scene.
    pub camera_pose: Vec<f32>,
    /// `point_offsets`.
    pub point_offsets: Vec<i64>,
    /// `points`, 3 per point.
    pub points: Vec<f32>,
    /// `normals`, 3 per point.
    pub normals: Vec<f32>,
    /// `part_id`.
    pub part_id: Vec<u16>,
    /// `class`.
    pub class: Vec<u8>,
    /// `instance`.
    pub instance: Vec<i16>,
    /// `npcs`, 3 per point.
    pub npcs: Vec<f32>,
    /// `instance_offsets`.
    pub instance_offsets: Vec<i64>,
    /// `instance_part_id`.
    pub instance_part_id: Vec<u16>,
    /// `instance_class`.
    pub instance_class: Vec<u8>,
    /// `instance_rotation`, 9 per instance.
    pub instance_rotation: Vec<f32>,
    /// `instance_translation`, 3 per instance.
    pub instance_translation: Vec<f32>,
    /// `instance_scale`.
    pub instance_scale: Vec<f32>,
    /// `instance_joint_kind`.
    pub instance_joint_kind: Vec<u8>,
    /// `instance_joint_position`.
    pub instance_joint_position: Vec<f32>,
    /// `instance_part_score`, 2 per instance.
    pub instance_part_score: Vec<f32>,
    /// `instance_sample_count`.
    pub instance_sample_count: Vec<i32>,
    /// `sample_offsets`.
    pub sample_offsets: Vec<i64>,
    /// `sample_point`.
    pub sample_point: Vec<i64>,
    /// `sample_instance`.
    pub sample_instance: Vec<i16>,
    /// `sample_score`, 2 per sample.
    pub sample_score: Vec<f32>,
    /// `sample_best_dir`, 6 per sample.
    pub sample_best_dir: Vec<f32>,
    /// `sample_best_dir_part`, 6 per sample.
    pub sample_best_dir_part: Vec<f32>,
    /// `trial_dir`, 6·D per sample.
    pub trial_dir: Vec<f32>,
    /// `trial_status`, 2·D per sample.
    pub trial_status: Vec<u8>,
    /// `trial_travel`, 2·D per sample.
    pub trial_travel: Vec<f32>,
}

trait Elem: Copy + Sized {
    const DTYPE: Dtype;
    const SIZE: usize;
    fn put(self, out: &mut Vec<u8>);
    fn get(b: &[u8]) -> Self;
}

macro_rules! elem {
    ($t:ty, $d:expr) => {
        impl Elem for $t {
            const DTYPE: Dtype = $d;
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn get(b: &[u8]) -> Self {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                <$t>::from_le_bytes(a)
            }
        }
    };
}
elem!(u8, Dtype::U8);
elem!(i16, Dtype::I16);
elem!(u16, Dtype::U16);
elem!(i32, Dtype::I32);
elem!(i64, Dtype::I64);
elem!(f32, Dtype::F32);

struct Out {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

impl Out {
    fn put<T: Elem>(&mut self, name: &str, shape: &[usize], data: &[T]) {
        let mut bytes = Vec::with_capacity(data.len() * T::SIZE);
        for v in data {
            v.put(&mut bytes);
        }
        self.tensors
            .push((name.to_owned(), T::DTYPE, shape.to_vec(), bytes));
    }
}

impl Shard {
    /// Scenes in the shard.
    pub fn scene_count(&self) -> usize {
        self.scene_index.len()
    }

    /// Sampled points in the shard.
    pub fn sample_count(&self) -> usize {
        self.sample_point.len()
    }

    /// Cloud points in the shard.
    pub fn point_count(&self) -> usize {
        self.part_id.len()
    }

    /// Trials in the shard (`P · 2 · D`).
    pub fn trial_count(&self) -> usize {
        self.trial_status.len()
    }

    /// Successful trials per primitive.
    pub fn successes(&self) -> [usize; 2] {
        let d = self.directions.max(1);
        let mut out = [0; 2];
        for (i, s) in self.trial_status.iter().enumerate() {
            if *s == 0 {
                out[(i / d) % 2] += 1;
            }
        }
        out
    }

    /// Rows `offsets[s]..offsets[s+1]` of scene `s` (local index) for one of the offset tensors.
    pub fn range(offsets: &[i64], s: usize) -> std::ops::Range<usize> {
        offsets[s] as usize..offsets[s + 1] as usize
    }

    /// The shard as safetensors bytes (deterministic: equal shards give equal bytes).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let (s, n, i, p, d) = (
            self.scene_count(),
            self.point_count(),
            self.instance_part_id.len(),
            self.sample_count(),
            self.directions,
        );
        let mut o = Out {
            tensors: Vec::new(),
        };
        o.put("scene_index", &[s], &self.scene_index);
        o.put("scene_category", &[s], &self.scene_category);
        o.put("camera_pose", &[s, 7], &self.camera_pose);
        o.put("point_offsets", &[s + 1], &self.point_offsets);
        o.put("points", &[n, 3], &self.points);
        o.put("normals", &[n, 3], &self.normals);
        o.put("part_id", &[n], &self.part_id);
        o.put("class", &[n], &self.class);
        o.put("instance", &[n], &self.instance);
        o.put("npcs", &[n, 3], &self.npcs);
        o.put("instance_offsets", &[s + 1], &self.instance_offsets);
        o.put("instance_part_id", &[i], &self.instance_part_id);
        o.put("instance_class", &[i], &self.instance_class);
        o.put("instance_rotation", &[i, 3, 3], &self.instance_rotation);
        o.put("instance_translation", &[i, 3], &self.instance_translation);
        o.put("instance_scale", &[i], &self.instance_scale);
        o.put("instance_joint_kind", &[i], &self.instance_joint_kind);
        o.put(
            "instance_joint_position",
            &[i],
            &self.instance_joint_position,
        );
        o.put("instance_part_score", &[i, 2], &self.instance_part_score);
        o.put("instance_sample_count", &[i], &self.instance_sample_count);
        o.put("sample_offsets", &[s + 1], &self.sample_offsets);
        o.put("sample_point", &[p], &self.sample_point);
        o.put("sample_instance", &[p], &self.sample_instance);
        o.put("sample_score", &[p, 2], &self.sample_score);
        o.put("sample_best_dir", &[p, 2, 3], &self.sample_best_dir);
        o.put(
            "sample_best_dir_part",
            &[p, 2, 3],
            &self.sample_best_dir_part,
        );
        o.put("trial_dir", &[p, 2, d, 3], &self.trial_dir);
        o.put("trial_status", &[p, 2, d], &self.trial_status);
        o.put("trial_travel", &[p, 2, d], &self.trial_travel);
        let mut views = Vec::with_capacity(o.tensors.len());
        for (name, dtype, shape, bytes) in &o.tensors {
            let view = TensorView::new(*dtype, shape.clone(), bytes).map_err(|e| {
                CollectError::Format {
                    path: "<memory>".into(),
                    field: name.clone(),
                    reason: format!("inconsistent shard buffer: {e}"),
                }
            })?;
            views.push((name.clone(), view));
        }
        let meta =
            std::collections::HashMap::from([("format".to_owned(), SHARD_FORMAT.to_owned())]);
        safetensors::serialize(views, Some(meta)).map_err(|e| CollectError::Format {
            path: "<memory>".into(),
            field: "<header>".into(),
            reason: e.to_string(),
        })
    }

    /// Writes the shard atomically: to `path` + `.tmp`, then renamed over `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        let tmp = path.with_extension("safetensors.tmp");
        std::fs::write(&tmp, &bytes).map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    }

    /// Reads and checks a shard file: every tensor present with its dtype and a shape that
    /// agrees with the others, offsets that start at 0, grow and end at the row counts, indices
    /// in range. Errors name the file and the tensor.
    pub fn read(path: &Path) -> Result<Shard> {
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        Self::from_bytes(path, &bytes)
    }

    /// Parses shard bytes (`path` is only used in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Shard> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| format_err(path, "<header>", format!("not a safetensors file: {e}")))?;
        let (_, meta) = SafeTensors::read_metadata(bytes)
            .map_err(|e| format_err(path, "<header>", format!("not a safetensors file: {e}")))?;
        let format = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("format").cloned())
            .unwrap_or_default();
        if format != SHARD_FORMAT {
            return Err(format_err(
                path,
                "__metadata__.format",
                format!("`{format}`, expected `{SHARD_FORMAT}`"),
            ));
        }
        let r = Reader { st: &st, path };
        let (scene_index, sh) = r.get::<i64>("scene_index", &[None])?;
        let s = sh[0];
        let (point_offsets, _) = r.get::<i64>("point_offsets", &[Some(s + 1)])?;
        let (instance_offsets, _) = r.get::<i64>("instance_offsets", &[Some(s + 1)])?;
        let (sample_offsets, _) = r.get::<i64>("sample_offsets", &[Some(s + 1)])?;
        let (part_id, sh) = r.get::<u16>("part_id", &[None])?;
        let n = sh[0];
        let (instance_part_id, sh) = r.get::<u16>("instance_part_id", &[None])?;
        let i = sh[0];
        let (sample_point, sh) = r.get::<i64>("sample_point", &[None])?;
        let p = sh[0];
        let (trial_status, sh) = r.get::<u8>("trial_status", &[Some(p), Some(2), None])?;
        let d = sh[2];
        r.offsets("point_offsets", &point_offsets, n)?;
        r.offsets("instance_offsets", &instance_offsets, i)?;
        r.offsets("sample_offsets", &sample_offsets, p)?;
        let shard = Shard {
            directions: d,
            scene_category: r.get("scene_category", &[Some(s)])?.0,
            camera_pose: r.get("camera_pose", &[Some(s), Some(7)])?.0,
            points: r.get("points", &[Some(n), Some(3)])?.0,
            normals: r.get("normals", &[Some(n), Some(3)])?.0,
            class: r.get("class", &[Some(n)])?.0,
            instance: r.get("instance", &[Some(n)])?.0,
            npcs: r.get("npcs", &[Some(n), Some(3)])?.0,
            instance_class: r.get("instance_class", &[Some(i)])?.0,
            instance_rotation: r.get("instance_rotation", &[Some(i), Some(3), Some(3)])?.0,
            instance_translation: r.get("instance_translation", &[Some(i), Some(3)])?.0,
            instance_scale: r.get("instance_scale", &[Some(i)])?.0,
            instance_joint_kind: r.get("instance_joint_kind", &[Some(i)])?.0,
            instance_joint_position: r.get("instance_joint_position", &[Some(i)])?.0,
            instance_part_score: r.get("instance_part_score", &[Some(i), Some(2)])?.0,
            instance_sample_count: r.get("instance_sample_count", &[Some(i)])?.0,
            sample_instance: r.get("sample_instance", &[Some(p)])?.0,
            sample_score: r.get("sample_score", &[Some(p), Some(2)])?.0,
            sample_best_dir: r.get("sample_best_dir", &[Some(p), Some(2), Some(3)])?.0,
            sample_best_dir_part: r
                .get("sample_best_dir_part", &[Some(p), Some(2), Some(3)])?
                .0,
            trial_dir: r.get("trial_dir", &[Some(p), Some(2), Some(d), Some(3)])?.0,
            trial_travel: r.get("trial_travel", &[Some(p), Some(2), Some(d)])?.0,
            scene_index,
            point_offsets,
            part_id,
            instance_offsets,
            instance_part_id,
            sample_offsets,
            sample_point,
            trial_status,
        };
        // Scene-local indices must stay inside their scene.
        for sc in 0..s {
            let points = Self::range(&shard.point_offsets, sc).len() as i64;
            let insts = Self::range(&shard.instance_offsets, sc).len() as i16;
            for k in Self::range(&shard.sample_offsets, sc) {
                if !(0..points).contains(&shard.sample_point[k]) {
                    return Err(format_err(
                        path,
                        "sample_point",
                        format!(
                            "row {k}: {} is outside scene {sc}'s cloud",
                            shard.sample_point[k]
                        ),
                    ));
                }
            }
            for k in Self::range(&shard.point_offsets, sc) {
                if shard.instance[k] >= insts || shard.instance[k] < -1 {
                    return Err(format_err(
                        path,
                        "instance",
                        format!(
                            "row {k}: {} is not an instance of scene {sc}",
                            shard.instance[k]
                        ),
                    ));
                }
            }
        }
        if let Some(bad) = shard.trial_status.iter().find(|s| **s as usize >= 7) {
            return Err(format_err(
                path,
                "trial_status",
                format!("unknown status {bad}"),
            ));
        }
        Ok(shard)
    }
}

struct Reader<'a> {
    st: &'a SafeTensors<'a>,
    path: &'a Path,
}

impl Reader<'_> {
    fn get<T: Elem>(&self, name: &str, shape: &[Option<usize>]) -> Result<(Vec<T>, Vec<usize>)> {
        let t = self
            .st
            .tensor(name)
            .map_err(|_| format_err(self.path, name, "missing"))?;
        if t.dtype() != T::DTYPE {
            return Err(format_err(
                self.path,
                name,
                format!("dtype {:?}, expected {:?}", t.dtype(), T::DTYPE),
            ));
        }
        let got = t.shape();
        let ok = got.len() == shape.len()
            && got
                .iter()
                .zip(shape)
                .all(|(g, e)| e.is_none_or(|e| e == *g));
        if !ok {
            return Err(format_err(
                self.path,
                name,
                format!("shape {got:?}, expected {shape:?} (None = any)"),
            ));
        }
        let data = t.data().chunks_exact(T::SIZE).map(T::get).collect();
        Ok((data, got.to_vec()))
    }

    fn offsets(&self, name: &str, offsets: &[i64], rows: usize) -> Result<()> {
        let ok = offsets.first() == Some(&0)
            && offsets.last() == Some(&(rows as i64))
            && offsets.windows(2).all(|w| w[0] <= w[1]);
        if ok {
            Ok(())
        } else {
            Err(format_err(
                self.path,
                name,
                format!("offsets must grow from 0 to {rows}"),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_scene() -> Shard {
        let (n, p, d) = (3, 1, 2);
        Shard {
            directions: d,
            scene_index: vec![4],
            scene_category: vec![2],
            camera_pose: vec![0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            point_offsets: vec![0, n as i64],
            points: vec![0.5; 3 * n],
            normals: vec![0.0; 3 * n],
            part_id: vec![0, 3, 3],
            class: vec![0, 5, 5],
            instance: vec![-1, 0, 0],
            npcs: vec![0.1; 3 * n],
            instance_offsets: vec![0, 1],
            instance_part_id: vec![3],
            instance_class: vec![5],
            instance_rotation: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            instance_translation: vec![0.2; 3],
            instance_scale: vec![0.5],
            instance_joint_kind: vec![2],
            instance_joint_position: vec![0.05],
            instance_part_score: vec![0.5, 0.0],
            instance_sample_count: vec![1],
            sample_offsets: vec![0, p as i64],
            sample_point: vec![1],
            sample_instance: vec![0],
            sample_score: vec![0.5, 0.0],
            sample_best_dir: vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            sample_best_dir_part: vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            trial_dir: vec![0.0; p * 2 * d * 3],
            trial_status: vec![0, 2, 2, 1],
            trial_travel: vec![0.01, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn round_trip_and_checks_name_the_tensor() {
        let shard = one_scene();
        let bytes = shard.to_bytes().expect("bytes");
        assert_eq!(bytes, shard.to_bytes().expect("again"), "deterministic");
        let back = Shard::from_bytes(Path::new("x.safetensors"), &bytes).expect("parse");
        assert_eq!(back, shard);
        assert_eq!(back.successes(), [1, 0]);

        let mut bad = shard.clone();
        bad.sample_point = vec![7];
        let bytes = bad.to_bytes().expect("bytes");
        let err = Shard::from_bytes(Path::new("x.safetensors"), &bytes)
            .expect_err("out-of-scene sample")
            .to_string();
        assert!(
            err.contains("x.safetensors") && err.contains("sample_point"),
            "{err}"
        );

        let mut bad = shard.clone();
        bad.point_offsets = vec![0, 2];
        let bytes = bad.to_bytes().expect("bytes");
        let err = Shard::from_bytes(Path::new("y.safetensors"), &bytes)
            .expect_err("bad offsets")
            .to_string();
        assert!(err.contains("point_offsets"), "{err}");

        let err = Shard::from_bytes(Path::new("z.safetensors"), &bytes[..40])
            .expect_err("truncated")
            .to_string();
        assert!(err.contains("z.safetensors"), "{err}");
    }
}
