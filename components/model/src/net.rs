//! The networks on candle (CPU): a DGCNN-lite backbone with fused EdgeConv and its per-point
//! heads (part class, NPCS, instance offset), the per-part affordance network over canonical
//! coordinates (point head `A_pre` + directions, part-score head) and the residual head over
//! the whole cloud (`A_res`).
//!
//! # Frames and inputs
//! - [`Model::forward`] takes a cloud `[N, in_channels]` (by default xyz in metres + unit
//!   normal, in the camera or world frame; callers centre it) and its kNN indices
//!   ([`crate::knn::knn`], `N × k`, computed once per cloud in plain Rust).
//! - [`Model::point_affordance`] takes one part's points in that part's canonical frame (NPCS
//!   units, from [`crate::pose`]); as it sees only canonical coordinates, its output does not
//!   change when the object moves.
//!
//! # Fused EdgeConv
//! A one-layer edge MLP `max_j relu(W_a x_i + W_b (x_j − x_i) + b)` equals
//! `relu(q(x_i) + max_j p(x_j))` with `q = (W_a − W_b) x + b` and `p = W_b x`. The layer
//! stores `q` and `p` directly (an invertible reparametrisation of `W_a`, `W_b`), so both
//! matmuls run on `N` rows instead of `N·k`; the gather is an `index_select` over the kNN rows.
//!
//! # Files
//! [`Model::save`] writes the weights as safetensors and a sidecar JSON (same path, extension
//! `json`) holding [`FORMAT_VERSION`] and the [`ModelConfig`]. [`Model::load`] checks both and
//! reports missing, truncated or mis-shaped tensors by file and tensor name.
//!
//! ```
//! use candle_core::Device;
//! use parta_model::{knn::knn, net::{cloud_tensor, Model, ModelConfig}};
//! let dev = Device::Cpu;
//! let model = Model::new(ModelConfig::tiny(), &dev, 0)?;
//! let xyz: Vec<[f32; 3]> = (0..64).map(|i| [i as f32 * 0.01, (i % 8) as f32 * 0.02, 0.0]).collect();
//! let normals = vec![[0.0, 0.0, 1.0]; xyz.len()];
//! let idx = knn(&xyz, model.config().k)?;
//! let out = model.forward(&cloud_tensor(&xyz, &normals, &dev)?, &idx)?;
//! assert_eq!(out.class_logits.dims(), &[64, parta_schemas::PartClass::COUNT]);
//! let aff = model.point_affordance(&out.npcs, parta_schemas::PartClass::HingeDoor)?; // NPCS stands in
//! assert_eq!(aff.score.dims(), &[64, 2]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Linear, Module, VarBuilder, VarMap};
use parta_schemas::PartClass;

use crate::ops::{self, Kernels};
use crate::rng::SplitMix64;

/// Version of the weights + sidecar format written by [`Model::save`].
pub const FORMAT_VERSION: u32 = 2;
/// The sidecar's `format` tag.
pub const FORMAT_TAG: &str = "parta-model";

/// Errors of building, running, saving and loading a [`Model`].
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The configuration is unusable.
    #[error("invalid model config: {0}")]
    InvalidConfig(String),
    /// An input tensor or index array does not fit the model.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The sidecar JSON is malformed.
    #[error("{path}: bad model sidecar: {source}")]
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// The sidecar names another format or version.
    #[error(
        "{path}: format {found_tag:?} version {found_version}, expected {FORMAT_TAG:?} version {FORMAT_VERSION}"
    )]
    UnsupportedFormat {
        /// The sidecar file.
        path: PathBuf,
        /// Its format tag.
        found_tag: String,
        /// Its version.
        found_version: u32,
    },
    /// The weights file is not valid safetensors (truncated, corrupt).
    #[error("{path}: corrupt weights file: {source}")]
    CorruptWeights {
        /// The weights file.
        path: PathBuf,
        /// The cause.
        source: candle_core::Error,
    },
    /// A tensor the model needs is not in the file.
    #[error("{path}: tensor {tensor:?} is missing")]
    MissingTensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
    },
    /// A tensor has the wrong shape or dtype.
    #[error(
        "{path}: tensor {tensor:?} has shape {found:?} ({found_dtype:?}), expected {expected:?} (F32)"
    )]
    TensorMismatch {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// Shape the model needs.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
        /// Dtype in the file.
        found_dtype: DType,
    },
    /// The file holds a tensor the model does not have (another architecture).
    #[error("{path}: unexpected tensor {tensor:?}")]
    UnexpectedTensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
    },
}

/// Channel sizes and neighbour count. Stored in the sidecar of saved weights.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ModelConfig {
    /// Per-point input channels (6: xyz in metres + unit normal).
    pub in_channels: usize,
    /// Output channels of each fused EdgeConv layer, in order.
    pub edge_channels: Vec<usize>,
    /// Width of the per-point embedding that is max-pooled into the global feature.
    pub embed_channels: usize,
    /// Width of the per-point feature the heads read.
    pub feature_channels: usize,
    /// Hidden width of the class and NPCS heads.
    pub head_hidden: usize,
    /// Hidden width of the point-level affordance head and the part-score head.
    pub affordance_hidden: usize,
    /// Hidden width of the residual head over the whole cloud.
    pub residual_hidden: usize,
    /// Number of part classes (the class head's width), [`PartClass::COUNT`].
    pub num_classes: usize,
    /// Neighbours per point in the kNN indices.
    pub k: usize,
    /// Hidden width of the point-level affordance head over the backbone's per-point
    /// features ([`Model::point_level`]): the network of the M-Where2Act baseline, which
    /// scores every point and proposes its directions in the cloud's own frame, with no parts
    /// and no canonical frame. 0 = no such head (the method's weights, and every file
    /// written before the field existed).
    #[serde(default)]
    pub point_level_hidden: usize,
    /// Whether the residual head reads the backbone's per-point features (`features` of
    /// [`Model::forward`]) instead of the cloud's points, as the paper's residual over the
    /// whole cloud does; the affordance stage then runs the backbone once more. `false` in
    /// every file written before the field existed.
    #[serde(default)]
    pub residual_from_features: bool,
    /// The axes the backbone sees each (centred) cloud in ([`ViewFrame`]). `world` in every
    /// file written before the field existed.
    #[serde(default)]
    pub view_frame: ViewFrame,
}

/// The axes the backbone reads a cloud in, besides centred on its centroid.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViewFrame {
    /// The world's: the object's orientation in the world is part of the input, so the heads
    /// hold only over the yaws the training showed.
    #[default]
    World,
    /// Turned about the vertical axis so that the camera lies along +x of the cloud's centroid
    /// ([`crate::infer::view_yaw`]): a scene turned about any vertical axis and moved, seen by
    /// the camera moved along with it, gives the backbone the same input (`parta eval
    /// invariance`). The turn comes from the camera's position, not from the cloud's surfaces,
    /// so a door that swings open during an episode does not turn the frame (a turn read from
    /// the mean normal swung a median 44° between closed and wide-open views of the same
    /// kind of scene: docs/benchmarks.md "A view frame").
    Camera,
}

impl Default for ModelConfig {
    /// The CPU-sized DGCNN-lite: 3 EdgeConv layers of 64 channels, k = 16.
    fn default() -> Self {
        Self {
            in_channels: 6,
            edge_channels: vec![64, 64, 64],
            embed_channels: 256,
            feature_channels: 128,
            head_hidden: 64,
            affordance_hidden: 64,
            residual_hidden: 32,
            num_classes: PartClass::COUNT,
            k: crate::knn::DEFAULT_K,
            point_level_hidden: 0,
            residual_from_features: false,
            view_frame: ViewFrame::World,
        }
    }
}

impl ModelConfig {
    /// A very small configuration for tests.
    pub fn tiny() -> Self {
        Self {
            in_channels: 6,
            edge_channels: vec![16, 16],
            embed_channels: 32,
            feature_channels: 32,
            head_hidden: 16,
            affordance_hidden: 16,
            residual_hidden: 8,
            num_classes: PartClass::COUNT,
            k: 8,
            point_level_hidden: 0,
            residual_from_features: false,
            view_frame: ViewFrame::World,
        }
    }

    /// Per-point channels the residual head reads besides `A_pre`: the backbone's features
    /// or the cloud's points ([`Self::residual_from_features`]).
    pub fn residual_input_channels(&self) -> usize {
        if self.residual_from_features {
            self.feature_channels
        } else {
            self.in_channels
        }
    }

    pub(crate) fn validate(&self) -> Result<(), ModelError> {
        let widths = [
            self.in_channels,
            self.embed_channels,
            self.feature_channels,
            self.head_hidden,
            self.affordance_hidden,
            self.residual_hidden,
            self.num_classes,
            self.k,
        ];
        if widths.contains(&0) || self.edge_channels.is_empty() || self.edge_channels.contains(&0) {
            return Err(ModelError::InvalidConfig(format!(
                "all widths and k must be > 0 and there must be an EdgeConv layer: {self:?}"
            )));
        }
        // A corrupt or hostile configuration must not make the process allocate what it
        // cannot (that aborts, it does not fail): every size bounded well above any model
        // this crate trains.
        if widths
            .iter()
            .chain(&self.edge_channels)
            .chain([&self.point_level_hidden])
            .any(|&w| w > MAX_WIDTH)
            || self.edge_channels.len() > MAX_EDGE_LAYERS
            || self.k > MAX_K
        {
            return Err(ModelError::InvalidConfig(format!(
                "widths must be at most {MAX_WIDTH}, k at most {MAX_K}, EdgeConv layers at most \
                 {MAX_EDGE_LAYERS}: {self:?}"
            )));
        }
        if self.num_classes != PartClass::COUNT {
            return Err(ModelError::InvalidConfig(format!(
                "num_classes must be {} (the part classes of the wire schema), got {}",
                PartClass::COUNT,
                self.num_classes
            )));
        }
        Ok(())
    }
}

/// Largest channel width a model configuration may ask for.
const MAX_WIDTH: usize = 4096;
/// Largest neighbourhood a model configuration may ask for.
const MAX_K: usize = 128;
/// Most EdgeConv layers a model configuration may ask for.
const MAX_EDGE_LAYERS: usize = 16;

/// Fused EdgeConv: `relu(q(x_i) + max_j p(x_j))` over the kNN rows `j` of each point `i`.
#[derive(Debug, Clone)]
struct EdgeConv {
    q: Linear,
    p: Linear,
    out: usize,
}

impl EdgeConv {
    fn new(inp: usize, out: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            q: candle_nn::linear(inp, out, vb.pp("q"))?,
            p: candle_nn::linear_no_bias(inp, out, vb.pp("p"))?,
            out,
        })
    }

    /// `x`: `[N, C]` contiguous; `idx`: `[N, k]` u32. Returns `[N, out]`.
    fn forward(
        &self,
        x: &Tensor,
        idx: &Tensor,
        kernels: Kernels,
        for_backward: bool,
    ) -> candle_core::Result<Tensor> {
        match kernels {
            Kernels::Stock => {
                let (n, k) = idx.dims2()?;
                let p = self.p.forward(x)?;
                let gathered = p.index_select(&idx.flatten_all()?, 0)?; // [N·k, out]
                let m = gathered.reshape((n, k, self.out))?.max(1)?;
                self.q.forward(x)?.add(&m)?.relu()
            }
            Kernels::Fused => {
                let m = ops::gather_max(&self.p.forward(x)?, idx, for_backward)?;
                let q = x.matmul(&self.q.weight().t()?)?;
                ops::bias_add_relu(&q, bias_of(&self.q)?, &m)
            }
        }
    }
}

fn bias_of(layer: &Linear) -> candle_core::Result<&Tensor> {
    layer
        .bias()
        .ok_or_else(|| candle_core::Error::Msg("layer has no bias".into()))
}

/// `x · Wᵀ + b`.
fn dense(layer: &Linear, x: &Tensor, kernels: Kernels) -> candle_core::Result<Tensor> {
    match (kernels, layer.bias()) {
        (Kernels::Fused, Some(b)) => ops::bias_add(&x.matmul(&layer.weight().t()?)?, b),
        _ => layer.forward(x),
    }
}

/// `relu(x · Wᵀ + b)`.
fn dense_relu(layer: &Linear, x: &Tensor, kernels: Kernels) -> candle_core::Result<Tensor> {
    match (kernels, layer.bias()) {
        (Kernels::Fused, Some(b)) => ops::bias_relu(&x.matmul(&layer.weight().t()?)?, b),
        _ => layer.forward(x)?.relu(),
    }
}

/// `relu((local · W_lᵀ + b_l) + pooled · W_gᵀ)`: a per-point layer that also reads the pooled
/// feature `[1, G]` of the whole set (the pooled term acts as a second bias).
fn local_global_relu(
    local_layer: &Linear,
    global_layer: &Linear,
    local: &Tensor,
    pooled: &Tensor,
    kernels: Kernels,
) -> candle_core::Result<Tensor> {
    match kernels {
        Kernels::Stock => local_layer
            .forward(local)?
            .broadcast_add(&global_layer.forward(pooled)?)?
            .relu(),
        Kernels::Fused => ops::bias_add_relu(
            &local.matmul(&local_layer.weight().t()?)?,
            bias_of(local_layer)?,
            &global_layer.forward(pooled)?,
        ),
    }
}

/// The max over rows `[R, C] → [1, C]` (max-pooling a point set).
fn pool(x: &Tensor, kernels: Kernels) -> candle_core::Result<Tensor> {
    match kernels {
        Kernels::Stock => x.max_keepdim(0),
        Kernels::Fused => ops::column_max(x),
    }
}

/// Per-point outputs of [`Model::forward`].
#[derive(Debug, Clone)]
pub struct Outputs {
    /// Per-point features `[N, feature_channels]` (for later heads: instances, residual).
    pub features: Tensor,
    /// Part class logits `[N, num_classes]`; column `c` is [`PartClass`] with wire value `c`.
    pub class_logits: Tensor,
    /// Predicted NPCS coordinates `[N, 3]`, in `[-0.5, 0.5]` (part canonical frame, unitless).
    pub npcs: Tensor,
    /// Predicted offset from each point to its instance's centroid `[N, 3]`, metres, in the
    /// input's frame (clustering input: `p + offset` gathers an instance around one point).
    pub offsets: Tensor,
}

/// Outputs of [`Model::point_affordance`] for one part. Column / row `j` of the per-primitive
/// outputs is [`parta_schemas::Primitive`] with wire value `j` (0 pull, 1 push).
#[derive(Debug, Clone)]
pub struct AffordanceOutputs {
    /// Point-level score `A_pre` in `(0, 1)`, `[M, 2]`.
    pub score: Tensor,
    /// Proposed interaction direction `[M, 2, 3]`, unit vectors in the part's canonical frame.
    pub direction: Tensor,
    /// Part-level score in `(0, 1)`, `[2]`.
    pub part_score: Tensor,
}

/// Outputs of [`Model::point_level`]. Column / row `j` is [`parta_schemas::Primitive`] with
/// wire value `j` (0 pull, 1 push).
#[derive(Debug, Clone)]
pub struct PointLevelOutputs {
    /// Per-point score in `(0, 1)`, `[N, 2]`.
    pub score: Tensor,
    /// Proposed interaction direction `[N, 2, 3]`, unit vectors in the input cloud's frame.
    pub direction: Tensor,
}

/// The point-level head: an MLP from the backbone's per-point features to 2 scores and 2
/// directions.
#[derive(Debug, Clone)]
struct PointLevelHead {
    hidden1: Linear,
    hidden2: Linear,
    out: Linear,
}

/// The DGCNN-lite with its heads. Owns its variables in a [`VarMap`] (for optimizers and I/O).
pub struct Model {
    config: ModelConfig,
    varmap: VarMap,
    device: Device,
    kernels: Kernels,
    gradients: bool,
    edges: Vec<EdgeConv>,
    embed: Linear,
    feat_local: Linear,
    feat_global: Linear,
    cls1: Linear,
    cls2: Linear,
    npcs1: Linear,
    npcs2: Linear,
    off1: Linear,
    off2: Linear,
    aff1: Linear,
    aff2: Linear,
    aff_local: Linear,
    aff_global: Linear,
    aff_out: Linear,
    part1: Linear,
    part2: Linear,
    res1: Linear,
    res2: Linear,
    res_local: Linear,
    res_global: Linear,
    res_out: Linear,
    point_level: Option<PointLevelHead>,
}

impl Model {
    /// A freshly initialised model on `device`; the initial weights are fixed by `seed`
    /// (uniform in `±sqrt(3 / fan_in)`, zero biases).
    pub fn new(config: ModelConfig, device: &Device, seed: u64) -> Result<Self, ModelError> {
        config.validate()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let mut edges = Vec::with_capacity(config.edge_channels.len());
        let mut c_in = config.in_channels;
        for (i, &c) in config.edge_channels.iter().enumerate() {
            edges.push(EdgeConv::new(c_in, c, vb.pp(format!("edge{i}")))?);
            c_in = c;
        }
        let local: usize = config.edge_channels.iter().sum();
        let (e, f, h, a) = (
            config.embed_channels,
            config.feature_channels,
            config.head_hidden,
            config.affordance_hidden,
        );
        let r = config.residual_hidden;
        let lin = |i, o, name: &str| candle_nn::linear(i, o, vb.pp(name));
        let model = Self {
            embed: lin(local, e, "embed")?,
            feat_local: lin(local, f, "feat_local")?,
            feat_global: candle_nn::linear_no_bias(e, f, vb.pp("feat_global"))?,
            cls1: lin(f, h, "cls1")?,
            cls2: lin(h, config.num_classes, "cls2")?,
            npcs1: lin(f, h, "npcs1")?,
            npcs2: lin(h, 3, "npcs2")?,
            off1: lin(f, h, "off1")?,
            off2: lin(h, 3, "off2")?,
            aff1: lin(3, a, "aff1")?,
            aff2: lin(a, a, "aff2")?,
            aff_local: lin(a, a, "aff_local")?,
            aff_global: candle_nn::linear_no_bias(a, a, vb.pp("aff_global"))?,
            aff_out: lin(a, 8, "aff_out")?,
            part1: lin(a + config.num_classes, a, "part1")?,
            part2: lin(a, 2, "part2")?,
            res1: lin(config.residual_input_channels() + 2, r, "res1")?,
            res2: lin(r, r, "res2")?,
            res_local: lin(r, r, "res_local")?,
            res_global: candle_nn::linear_no_bias(r, r, vb.pp("res_global"))?,
            res_out: lin(r, 2, "res_out")?,
            point_level: match config.point_level_hidden {
                0 => None,
                p => Some(PointLevelHead {
                    hidden1: lin(f, p, "point_level.hidden1")?,
                    hidden2: lin(p, p, "point_level.hidden2")?,
                    out: lin(p, 8, "point_level.out")?,
                }),
            },
            edges,
            config,
            varmap,
            device: device.clone(),
            kernels: Kernels::default(),
            gradients: true,
        };
        model.init_deterministic(seed)?;
        Ok(model)
    }

    fn init_deterministic(&self, seed: u64) -> Result<(), ModelError> {
        let mut rng = SplitMix64::new(seed);
        for (name, var) in self.sorted_vars() {
            let dims = var.dims().to_vec();
            let count: usize = dims.iter().product();
            let values: Vec<f32> = if name.ends_with("weight") && dims.len() == 2 {
                let bound = (3.0 / dims[1] as f64).sqrt();
                (0..count)
                    .map(|_| rng.uniform(-bound, bound) as f32)
                    .collect()
            } else {
                vec![0.0; count]
            };
            var.set(&Tensor::from_vec(values, dims, &self.device)?)?;
        }
        Ok(())
    }

    pub(crate) fn sorted_vars(&self) -> Vec<(String, Var)> {
        let data = self
            .varmap
            .data()
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// The same model running `kernels` for its hot spots (default [`Kernels::Fused`]; the
    /// outputs agree within float rounding, see [`crate::ops`]).
    pub fn with_kernels(mut self, kernels: Kernels) -> Self {
        self.kernels = kernels;
        self
    }

    /// Whether forward passes keep what the fused ops' backward needs (default `true`;
    /// [`Model::load`] gives `false`, as loaded weights serve inference): without it a forward
    /// costs less and a backward through it fails with a clear error.
    pub fn with_gradients(mut self, gradients: bool) -> Self {
        self.gradients = gradients;
        self
    }

    /// Whether forward passes support a backward pass ([`Self::with_gradients`]).
    pub fn records_gradients(&self) -> bool {
        self.gradients
    }

    /// The implementation of the hot spots this model runs.
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// The configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The trainable variables (for an optimizer such as `candle_nn::AdamW`), sorted by name.
    pub fn vars(&self) -> Vec<Var> {
        self.sorted_vars().into_iter().map(|(_, v)| v).collect()
    }

    /// The device the model runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Runs the backbone and the class and NPCS heads on one cloud.
    ///
    /// `points`: `[N, in_channels]` f32 (xyz in metres + normal; centred by the caller).
    /// `knn`: `N × k` neighbour indices (row-major, each `< N`), e.g. from [`crate::knn::knn`].
    pub fn forward(&self, points: &Tensor, knn: &[u32]) -> Result<Outputs, ModelError> {
        let (n, c) = points.dims2().map_err(|_| {
            ModelError::InvalidInput(format!("points must be [N, C], got {:?}", points.dims()))
        })?;
        if c != self.config.in_channels || points.dtype() != DType::F32 {
            return Err(ModelError::InvalidInput(format!(
                "points must be [N, {}] f32, got {:?} {:?}",
                self.config.in_channels,
                points.dims(),
                points.dtype()
            )));
        }
        let k = self.config.k;
        if n == 0 || knn.len() != n * k {
            return Err(ModelError::InvalidInput(format!(
                "knn must hold N·k = {n}·{k} indices, got {}",
                knn.len()
            )));
        }
        if let Some(bad) = knn.iter().find(|&&j| j as usize >= n) {
            return Err(ModelError::InvalidInput(format!(
                "knn index {bad} out of range for {n} points"
            )));
        }
        let kr = self.kernels;
        let idx = Tensor::from_slice(knn, (n, k), &self.device)?;
        let mut x = points.contiguous()?;
        let mut locals = Vec::with_capacity(self.edges.len());
        for layer in &self.edges {
            x = layer.forward(&x, &idx, kr, self.gradients)?;
            locals.push(x.clone());
        }
        // Contiguous copy: a strided `cat` result is rejected by `Linear` (notes/candle-cpu.md).
        let local = Tensor::cat(&locals, 1)?.contiguous()?;
        let global = pool(&dense_relu(&self.embed, &local, kr)?, kr)?; // [1, E]
        let features = local_global_relu(&self.feat_local, &self.feat_global, &local, &global, kr)?;
        let class_logits = dense(&self.cls2, &dense_relu(&self.cls1, &features, kr)?, kr)?;
        let npcs = candle_nn::ops::sigmoid(&dense(
            &self.npcs2,
            &dense_relu(&self.npcs1, &features, kr)?,
            kr,
        )?)?
        .affine(1.0, -0.5)?;
        let offsets = dense(&self.off2, &dense_relu(&self.off1, &features, kr)?, kr)?;
        Ok(Outputs {
            features,
            class_logits,
            npcs,
            offsets,
        })
    }

    /// Point-level affordance (`A_pre`, directions) and the part score of one part, from its
    /// points in the part's canonical frame.
    ///
    /// `canonical`: `[M, 3]` f32, NPCS units (e.g. `Similarity::apply_inverse` of the observed
    /// points); `class`: the part's class. A PointNet over the part: per-point MLP, max-pool over
    /// the part, then a point head on local + pooled features and a part head on the pooled
    /// feature and the class. It sees only canonical coordinates, so its output does not change
    /// when the object moves.
    pub fn point_affordance(
        &self,
        canonical: &Tensor,
        class: PartClass,
    ) -> Result<AffordanceOutputs, ModelError> {
        let m = match canonical.dims() {
            [m, 3] if *m > 0 && canonical.dtype() == DType::F32 => *m,
            d => {
                return Err(ModelError::InvalidInput(format!(
                    "canonical points must be [M > 0, 3] f32, got {d:?} {:?}",
                    canonical.dtype()
                )));
            }
        };
        let kr = self.kernels;
        let x = canonical.contiguous()?;
        let h = dense_relu(&self.aff2, &dense_relu(&self.aff1, &x, kr)?, kr)?;
        let g = pool(&h, kr)?; // [1, A]
        let z = local_global_relu(&self.aff_local, &self.aff_global, &h, &g, kr)?;
        let (score, direction) = scores_and_directions(&dense(&self.aff_out, &z, kr)?, m)?;
        let mut onehot = vec![0f32; self.config.num_classes];
        if let Some(slot) = onehot.get_mut(class.index() as usize) {
            *slot = 1.0;
        }
        let onehot = Tensor::from_vec(onehot, (1, self.config.num_classes), &self.device)?;
        let part_in = Tensor::cat(&[&g, &onehot], 1)?.contiguous()?;
        let part_score = candle_nn::ops::sigmoid(&dense(
            &self.part2,
            &dense_relu(&self.part1, &part_in, kr)?,
            kr,
        )?)?
        .squeeze(0)?;
        Ok(AffordanceOutputs {
            score,
            direction,
            part_score,
        })
    }

    /// The residual head over the whole cloud: `A_res` `[N, 2]` in `(-0.5, 0.5)` from the
    /// cloud's points `[N, in_channels]` (as given to [`Self::forward`]), or its backbone
    /// features `[N, feature_channels]` when [`ModelConfig::residual_from_features`], and
    /// `A_pre` `[N, 2]` (0 for points outside every part). `A = clamp(A_pre + A_res, 0, 1)`.
    pub fn residual(&self, points: &Tensor, a_pre: &Tensor) -> Result<Tensor, ModelError> {
        let (n, c) = points.dims2().map_err(|_| {
            ModelError::InvalidInput(format!("points must be [N, C], got {:?}", points.dims()))
        })?;
        let want = self.config.residual_input_channels();
        if c != want || a_pre.dims() != [n, 2] {
            return Err(ModelError::InvalidInput(format!(
                "residual needs {} [N, {want}] and A_pre [N, 2], got {:?} and {:?}",
                if self.config.residual_from_features {
                    "features"
                } else {
                    "points"
                },
                points.dims(),
                a_pre.dims()
            )));
        }
        let kr = self.kernels;
        let x = Tensor::cat(&[points, a_pre], 1)?.contiguous()?;
        let h = dense_relu(&self.res2, &dense_relu(&self.res1, &x, kr)?, kr)?;
        let g = pool(&h, kr)?;
        let z = local_global_relu(&self.res_local, &self.res_global, &h, &g, kr)?;
        Ok(dense(&self.res_out, &z, kr)?.tanh()?.affine(0.5, 0.0)?)
    }

    /// Whether these weights carry the point-level head ([`ModelConfig::point_level_hidden`]).
    pub fn has_point_level_head(&self) -> bool {
        self.point_level.is_some()
    }

    /// The point-level affordance of the M-Where2Act baseline: per point of the cloud, a score
    /// and a direction per primitive, read from the backbone's features (`features` of
    /// [`Self::forward`], `[N, feature_channels]`), in the frame of the points given to it.
    ///
    /// Errors: the weights have no point-level head, or `features` has the wrong shape.
    pub fn point_level(&self, features: &Tensor) -> Result<PointLevelOutputs, ModelError> {
        let Some(head) = &self.point_level else {
            return Err(ModelError::InvalidConfig(
                "these weights have no point-level head (point_level_hidden = 0)".into(),
            ));
        };
        let n = match features.dims() {
            [n, f] if *n > 0 && *f == self.config.feature_channels => *n,
            d => {
                return Err(ModelError::InvalidInput(format!(
                    "features must be [N > 0, {}], got {d:?}",
                    self.config.feature_channels
                )));
            }
        };
        let kr = self.kernels;
        let h = dense_relu(
            &head.hidden2,
            &dense_relu(&head.hidden1, &features.contiguous()?, kr)?,
            kr,
        )?;
        let (score, direction) = scores_and_directions(&dense(&head.out, &h, kr)?, n)?;
        Ok(PointLevelOutputs { score, direction })
    }

    /// Sidecar path for a weights path: same path with extension `json`.
    pub fn sidecar_path(weights: &Path) -> PathBuf {
        weights.with_extension("json")
    }

    /// Writes the weights (safetensors) to `weights` and the sidecar JSON next to it.
    pub fn save(&self, weights: &Path) -> Result<(), ModelError> {
        let sidecar = Self::sidecar_path(weights);
        let meta = Sidecar {
            format: FORMAT_TAG.to_string(),
            format_version: FORMAT_VERSION,
            config: self.config.clone(),
        };
        let text = serde_json::to_string_pretty(&meta).map_err(|source| ModelError::Sidecar {
            path: sidecar.clone(),
            source,
        })?;
        std::fs::write(&sidecar, text).map_err(|source| ModelError::Io {
            path: sidecar.clone(),
            source,
        })?;
        self.varmap.save(weights).map_err(|source| match source {
            candle_core::Error::Io(source) => ModelError::Io {
                path: weights.to_path_buf(),
                source,
            },
            other => ModelError::Candle(other),
        })?;
        Ok(())
    }

    /// Reads a model written by [`Model::save`]: the sidecar gives the config, the weights file
    /// must hold exactly the model's tensors with the right shapes (F32).
    pub fn load(weights: &Path, device: &Device) -> Result<Self, ModelError> {
        let sidecar = Self::sidecar_path(weights);
        let text = std::fs::read_to_string(&sidecar).map_err(|source| ModelError::Io {
            path: sidecar.clone(),
            source,
        })?;
        let meta: Sidecar = serde_json::from_str(&text).map_err(|source| ModelError::Sidecar {
            path: sidecar.clone(),
            source,
        })?;
        if meta.format != FORMAT_TAG || meta.format_version != FORMAT_VERSION {
            return Err(ModelError::UnsupportedFormat {
                path: sidecar,
                found_tag: meta.format,
                found_version: meta.format_version,
            });
        }
        meta.config.validate().map_err(|e| {
            ModelError::InvalidConfig(format!("{}: config: {e}", sidecar.display()))
        })?;
        let model = Self::new(meta.config, device, 0)?.with_gradients(false);
        model.load_weights(weights)?;
        Ok(model)
    }

    /// Overwrites this model's weights from a safetensors file, checking names and shapes.
    pub fn load_weights(&self, weights: &Path) -> Result<(), ModelError> {
        self.load_weights_except(weights, |_| false).map(|_| ())
    }

    /// Starts training from another run's weights (`parta train --init`): every tensor is
    /// taken from `weights` except those whose shape the two runs' head options decide — the
    /// residual's input layer (`residual_from_features`) and the point-level head
    /// (`point_level_hidden`) — which keep this model's initialisation when the file's differ
    /// or are absent. A backbone pre-trained on scene-only data (no residual signal there)
    /// can so start a run whose residual reads the backbone's features. Returns the tensors
    /// left at initialisation; any other difference is refused as [`Self::load_weights`] does.
    pub fn load_init_weights(&self, weights: &Path) -> Result<Vec<String>, ModelError> {
        self.load_weights_except(weights, |name| {
            name == "res1.weight" || name.starts_with("point_level.")
        })
    }

    /// [`Self::load_weights`] where a tensor `optional` names may be missing or shaped
    /// otherwise in the file (it is then left as it is, and named in the result) and may be
    /// in the file when the model has none.
    fn load_weights_except(
        &self,
        weights: &Path,
        optional: impl Fn(&str) -> bool,
    ) -> Result<Vec<String>, ModelError> {
        let path = weights.to_path_buf();
        if let Err(source) = std::fs::metadata(weights) {
            return Err(ModelError::Io { path, source });
        }
        let mut tensors = candle_core::safetensors::load(weights, &self.device).map_err(
            |source| match source {
                candle_core::Error::Io(source) => ModelError::Io {
                    path: path.clone(),
                    source,
                },
                source => ModelError::CorruptWeights {
                    path: path.clone(),
                    source,
                },
            },
        )?;
        // Check everything before changing any variable, so a failed load leaves the model as is.
        let vars = self.sorted_vars();
        let mut kept = Vec::new();
        for (name, var) in &vars {
            let fits = |t: &Tensor| t.dims() == var.dims() && t.dtype() == DType::F32;
            if optional(name) && !tensors.get(name).is_some_and(fits) {
                kept.push(name.clone());
                continue;
            }
            let Some(t) = tensors.get(name) else {
                return Err(ModelError::MissingTensor {
                    path,
                    tensor: name.clone(),
                });
            };
            if !fits(t) {
                return Err(ModelError::TensorMismatch {
                    path,
                    tensor: name.clone(),
                    expected: var.dims().to_vec(),
                    found: t.dims().to_vec(),
                    found_dtype: t.dtype(),
                });
            }
        }
        let mut extra: Vec<&String> = tensors
            .keys()
            .filter(|k| !optional(k) && !vars.iter().any(|(n, _)| n == *k))
            .collect();
        extra.sort();
        if let Some(name) = extra.first() {
            return Err(ModelError::UnexpectedTensor {
                path,
                tensor: (*name).clone(),
            });
        }
        for (name, var) in &vars {
            if kept.contains(name) {
                continue;
            }
            if let Some(t) = tensors.remove(name) {
                var.set(&t)?;
            }
        }
        Ok(kept)
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("config", &self.config)
            .field("device", &self.device)
            .field("kernels", &self.kernels)
            .field("gradients", &self.gradients)
            .finish_non_exhaustive()
    }
}

/// Per-point scores `[M, 2]` (sigmoid) and unit directions `[M, 2, 3]` from a head's raw
/// `[M, 8]` output (2 score logits, then 2 unnormalised directions).
fn scores_and_directions(out: &Tensor, m: usize) -> candle_core::Result<(Tensor, Tensor)> {
    let score = candle_nn::ops::sigmoid(&out.narrow(1, 0, 2)?.contiguous()?)?;
    let dir = out.narrow(1, 2, 6)?.contiguous()?.reshape((m, 2, 3))?;
    let norm = dir.sqr()?.sum_keepdim(2)?.affine(1.0, 1e-12)?.sqrt()?;
    Ok((score, dir.broadcast_div(&norm)?))
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Sidecar {
    format: String,
    format_version: u32,
    config: ModelConfig,
}

/// Helper: a cloud as a `[N, 6]` f32 tensor from xyz (metres) and normals.
pub fn cloud_tensor(
    xyz: &[[f32; 3]],
    normals: &[[f32; 3]],
    device: &Device,
) -> Result<Tensor, ModelError> {
    if xyz.len() != normals.len() {
        return Err(ModelError::InvalidInput(format!(
            "{} points but {} normals",
            xyz.len(),
            normals.len()
        )));
    }
    let flat: Vec<f32> = xyz
        .iter()
        .zip(normals)
        .flat_map(|(p, nrm)| [p[0], p[1], p[2], nrm[0], nrm[1], nrm[2]])
        .collect();
    Ok(Tensor::from_vec(flat, (xyz.len(), 6), device)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knn::knn;

    fn toy_cloud(seed: u64, n: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let mut rng = SplitMix64::new(seed);
        let xyz: Vec<[f32; 3]> = (0..n)
            .map(|_| [0; 3].map(|_| rng.uniform(-1.0, 1.0) as f32))
            .collect();
        let normals: Vec<[f32; 3]> = (0..n)
            .map(|_| {
                let v = [0; 3].map(|_| rng.normal());
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
                v.map(|c| (c / l) as f32)
            })
            .collect();
        (xyz, normals)
    }

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("parta-model-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("tmp dir");
        d
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        a.sub(b)
            .and_then(|d| d.abs())
            .and_then(|d| d.flatten_all())
            .and_then(|d| d.max(0))
            .and_then(|d| d.to_scalar::<f32>())
            .expect("diff")
    }

    #[test]
    fn forward_shapes() {
        let dev = Device::Cpu;
        let cfg = ModelConfig::default();
        let model = Model::new(cfg.clone(), &dev, 1).expect("model");
        let n = 512;
        let (xyz, nrm) = toy_cloud(1, n);
        let idx = knn(&xyz, cfg.k).expect("knn");
        let pts = cloud_tensor(&xyz, &nrm, &dev).expect("tensor");
        let out = model.forward(&pts, &idx).expect("forward");
        assert_eq!(out.features.dims(), &[n, cfg.feature_channels]);
        assert_eq!(out.class_logits.dims(), &[n, PartClass::COUNT]);
        assert_eq!(out.npcs.dims(), &[n, 3]);
        let npcs: Vec<Vec<f32>> = out.npcs.to_vec2().expect("npcs");
        assert!(npcs.iter().flatten().all(|v| v.abs() <= 0.5));
        assert_eq!(out.offsets.dims(), &[n, 3]);
        let aff = model
            .point_affordance(&out.npcs, PartClass::HingeDoor)
            .expect("affordance");
        assert_eq!(aff.score.dims(), &[n, 2]);
        assert_eq!(aff.direction.dims(), &[n, 2, 3]);
        assert_eq!(aff.part_score.dims(), &[2]);
        let res = model.residual(&pts, &aff.score).expect("residual");
        assert_eq!(res.dims(), &[n, 2]);
        let dirs: Vec<Vec<f32>> = aff
            .direction
            .reshape((2 * n, 3))
            .and_then(|d| d.to_vec2())
            .expect("dirs");
        for d in dirs {
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            assert!((l - 1.0).abs() < 1e-4);
        }
        // Bad inputs are typed errors.
        assert!(matches!(
            model.forward(&pts, &idx[..idx.len() - 1]),
            Err(ModelError::InvalidInput(_))
        ));
        let mut bad = idx.clone();
        bad[3] = n as u32;
        assert!(matches!(
            model.forward(&pts, &bad),
            Err(ModelError::InvalidInput(_))
        ));
    }

    #[test]
    fn fused_kernels_match_stock_in_values_and_gradients() {
        let dev = Device::Cpu;
        let cfg = ModelConfig::default();
        let fused = Model::new(cfg.clone(), &dev, 11).expect("model");
        assert_eq!(fused.kernels(), Kernels::Fused);
        let n = 700;
        let (xyz, nrm) = toy_cloud(4, n);
        let idx = knn(&xyz, cfg.k).expect("knn");
        let pts = cloud_tensor(&xyz, &nrm, &dev).expect("tensor");
        // One loss over every head, so every variable gets a gradient.
        let run = |model: &Model| {
            let out = model.forward(&pts, &idx).expect("forward");
            let aff = model
                .point_affordance(&out.npcs, PartClass::HingeDoor)
                .expect("affordance");
            let res = model.residual(&pts, &aff.score).expect("residual");
            let loss = [
                out.class_logits.sqr().expect("sqr"),
                out.npcs.clone(),
                out.offsets.sqr().expect("sqr"),
                aff.score.clone(),
                aff.direction.clone(),
                aff.part_score.clone(),
                res.clone(),
            ]
            .iter()
            .map(|t| t.sum_all().expect("sum"))
            .reduce(|a, b| a.add(&b).expect("add"))
            .expect("loss");
            let grads = loss.backward().expect("backward");
            let per_var: Vec<Tensor> = model
                .vars()
                .iter()
                .map(|v| {
                    grads
                        .get(v)
                        .cloned()
                        .expect("every variable has a gradient")
                })
                .collect();
            (out, aff, res, per_var)
        };
        let (a_out, a_aff, a_res, a_grads) = run(&fused);
        let stock = fused.with_kernels(Kernels::Stock);
        let (b_out, b_aff, b_res, b_grads) = run(&stock);
        for (name, a, b) in [
            ("class", &a_out.class_logits, &b_out.class_logits),
            ("npcs", &a_out.npcs, &b_out.npcs),
            ("offsets", &a_out.offsets, &b_out.offsets),
            ("score", &a_aff.score, &b_aff.score),
            ("direction", &a_aff.direction, &b_aff.direction),
            ("part", &a_aff.part_score, &b_aff.part_score),
            ("residual", &a_res, &b_res),
        ] {
            let d = max_abs_diff(a, b);
            assert!(d == 0.0, "{name}: fused and stock differ by {d}");
        }
        for (((name, _), a), b) in stock.sorted_vars().iter().zip(&a_grads).zip(&b_grads) {
            let scale = b.abs().and_then(|t| t.flatten_all()).and_then(|t| t.max(0));
            let scale = scale
                .and_then(|t| t.to_scalar::<f32>())
                .expect("scale")
                .max(1e-3);
            let d = max_abs_diff(a, b);
            assert!(
                d <= 1e-3 * scale,
                "gradient of {name}: fused and stock differ by {d} (scale {scale})"
            );
        }
        // A model for inference gives the same outputs, and refuses a backward pass clearly.
        let inference = stock.with_kernels(Kernels::Fused).with_gradients(false);
        let out = inference.forward(&pts, &idx).expect("forward");
        assert!(max_abs_diff(&out.class_logits, &a_out.class_logits) == 0.0);
        let err = out
            .class_logits
            .sum_all()
            .and_then(|l| l.backward())
            .expect_err("no backward without gradients")
            .to_string();
        assert!(err.contains("with_gradients(true)"), "{err}");
    }

    #[test]
    fn the_baselines_heads_round_trip_and_older_sidecars_read_without_them() {
        let dev = Device::Cpu;
        let dir = tmp_dir("options");
        let cfg = ModelConfig {
            point_level_hidden: 8,
            residual_from_features: true,
            ..ModelConfig::tiny()
        };
        let model = Model::new(cfg.clone(), &dev, 7).expect("model");
        let path = dir.join("both.safetensors");
        model.save(&path).expect("save");
        let loaded = Model::load(&path, &dev).expect("load");
        assert_eq!(loaded.config(), &cfg);
        assert!(loaded.has_point_level_head());
        let (xyz, nrm) = toy_cloud(2, 64);
        let idx = knn(&xyz, cfg.k).expect("knn");
        let pts = cloud_tensor(&xyz, &nrm, &dev).expect("tensor");
        let (a, b) = (
            model.forward(&pts, &idx).expect("a"),
            loaded.forward(&pts, &idx).expect("b"),
        );
        let (la, lb) = (
            model.point_level(&a.features).expect("a"),
            loaded.point_level(&b.features).expect("b"),
        );
        assert_eq!(max_abs_diff(&la.score, &lb.score), 0.0);
        assert_eq!(max_abs_diff(&la.direction, &lb.direction), 0.0);
        let norms: Vec<f32> = la
            .direction
            .sqr()
            .and_then(|d| d.sum(2))
            .and_then(|d| d.flatten_all())
            .and_then(|d| d.to_vec1())
            .expect("norms");
        assert!(norms.iter().all(|n| (n - 1.0).abs() < 1e-4), "{norms:?}");
        // This residual reads features: the cloud's points are refused, naming what it needs.
        let a_pre = Tensor::zeros((64, 2), DType::F32, &dev).expect("zeros");
        let (ra, rb) = (
            model.residual(&a.features, &a_pre).expect("a"),
            loaded.residual(&b.features, &a_pre).expect("b"),
        );
        assert_eq!(max_abs_diff(&ra, &rb), 0.0);
        let err = model.residual(&pts, &a_pre).expect_err("points");
        assert!(err.to_string().contains("features [N, 32]"), "{err}");

        // A sidecar written before the options existed reads as the method's network.
        let plain = Model::new(ModelConfig::tiny(), &dev, 7).expect("model");
        let old = dir.join("old.safetensors");
        plain.save(&old).expect("save");
        let sidecar = Model::sidecar_path(&old);
        let mut doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&sidecar).expect("read")).expect("json");
        let config = doc["config"].as_object_mut().expect("config");
        assert!(config.remove("point_level_hidden").is_some());
        assert!(config.remove("residual_from_features").is_some());
        assert!(config.remove("view_frame").is_some());
        std::fs::write(&sidecar, doc.to_string()).expect("write");
        let loaded = Model::load(&old, &dev).expect("old sidecar");
        assert_eq!(loaded.config(), &ModelConfig::tiny());
        assert!(!loaded.has_point_level_head());
        // The weights of a model with the head under the old sidecar: an unexpected tensor.
        std::fs::copy(&path, &old).expect("copy");
        match Model::load(&old, &dev) {
            Err(ModelError::UnexpectedTensor { tensor, .. }) => {
                assert!(tensor.starts_with("point_level"), "{tensor}")
            }
            Err(ModelError::TensorMismatch { tensor, .. }) => assert_eq!(tensor, "res1.weight"),
            other => panic!("expected a tensor error, got {other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn save_load_round_trip_and_errors() {
        let dev = Device::Cpu;
        let cfg = ModelConfig::tiny();
        let model = Model::new(cfg.clone(), &dev, 7).expect("model");
        let (xyz, nrm) = toy_cloud(2, 128);
        let idx = knn(&xyz, cfg.k).expect("knn");
        let pts = cloud_tensor(&xyz, &nrm, &dev).expect("tensor");
        let dir = tmp_dir("io");
        let path = dir.join("m.safetensors");
        model.save(&path).expect("save");
        let loaded = Model::load(&path, &dev).expect("load");
        assert_eq!(loaded.config(), &cfg);
        assert!(
            !loaded.records_gradients(),
            "loaded weights serve inference"
        );
        let (a, b) = (
            model.forward(&pts, &idx).expect("a"),
            loaded.forward(&pts, &idx).expect("b"),
        );
        assert_eq!(max_abs_diff(&a.class_logits, &b.class_logits), 0.0);
        assert_eq!(max_abs_diff(&a.npcs, &b.npcs), 0.0);
        assert_eq!(max_abs_diff(&a.offsets, &b.offsets), 0.0);
        let (pa, pb) = (
            model
                .point_affordance(&a.npcs, PartClass::SliderDrawer)
                .expect("a"),
            loaded
                .point_affordance(&a.npcs, PartClass::SliderDrawer)
                .expect("b"),
        );
        assert_eq!(max_abs_diff(&pa.score, &pb.score), 0.0);
        assert_eq!(max_abs_diff(&pa.direction, &pb.direction), 0.0);
        assert_eq!(max_abs_diff(&pa.part_score, &pb.part_score), 0.0);
        let (ra, rb) = (
            model.residual(&pts, &pa.score).expect("a"),
            loaded.residual(&pts, &pa.score).expect("b"),
        );
        assert_eq!(max_abs_diff(&ra, &rb), 0.0);

        // A configuration asking for more than any model needs (found by tests/tests/fuzz.rs:
        // a width of 4294967296 aborted the process on allocation) is refused, naming the file.
        let sidecar = Model::sidecar_path(&path);
        let good_sidecar = std::fs::read_to_string(&sidecar).expect("sidecar");
        let huge = good_sidecar.replacen(
            &format!("\"embed_channels\": {}", cfg.embed_channels),
            "\"embed_channels\": 4294967296",
            1,
        );
        assert_ne!(huge, good_sidecar, "the sidecar names embed_channels");
        std::fs::write(&sidecar, huge).expect("write");
        let e = Model::load(&path, &dev).expect_err("huge width");
        assert!(
            e.to_string().contains("m.json") && e.to_string().contains("at most"),
            "{e}"
        );
        std::fs::write(&sidecar, good_sidecar).expect("write");

        // Missing file.
        let missing = dir.join("none.safetensors");
        assert!(matches!(
            Model::load(&missing, &dev),
            Err(ModelError::Io { .. })
        ));
        // Truncated weights.
        let bytes = std::fs::read(&path).expect("read");
        let trunc = dir.join("trunc.safetensors");
        std::fs::write(&trunc, &bytes[..bytes.len() / 2]).expect("write");
        std::fs::copy(Model::sidecar_path(&path), Model::sidecar_path(&trunc)).expect("copy");
        match Model::load(&trunc, &dev) {
            Err(ModelError::CorruptWeights { path, .. }) => assert_eq!(path, trunc),
            other => panic!("expected CorruptWeights, got {other:?}"),
        }
        // Wrong shape: a model with wider heads saved under the tiny sidecar.
        let wide = Model::new(
            ModelConfig {
                head_hidden: cfg.head_hidden + 1,
                ..cfg.clone()
            },
            &dev,
            7,
        )
        .expect("wide");
        let wrong = dir.join("wrong.safetensors");
        wide.save(&wrong).expect("save wide");
        std::fs::copy(Model::sidecar_path(&path), Model::sidecar_path(&wrong)).expect("copy");
        match Model::load(&wrong, &dev) {
            Err(ModelError::TensorMismatch { path, tensor, .. }) => {
                assert_eq!(path, wrong);
                assert!(tensor.starts_with("cls"), "{tensor}");
                let msg = Model::load(&wrong, &dev).expect_err("err").to_string();
                assert!(
                    msg.contains("wrong.safetensors") && msg.contains(&tensor),
                    "{msg}"
                );
            }
            other => panic!("expected TensorMismatch, got {other:?}"),
        }
        // Missing tensor: the default-size model needs a third EdgeConv layer.
        let three = Model::new(
            ModelConfig {
                edge_channels: vec![16, 16, 16],
                ..cfg.clone()
            },
            &dev,
            7,
        )
        .expect("three");
        match three.load_weights(&path) {
            Err(ModelError::MissingTensor { tensor, .. }) => assert!(tensor.starts_with("edge2")),
            other => panic!("expected MissingTensor, got {other:?}"),
        }
        // Unknown format version.
        let text = std::fs::read_to_string(Model::sidecar_path(&path)).expect("sidecar");
        let v2 = dir.join("v2.safetensors");
        std::fs::copy(&path, &v2).expect("copy");
        std::fs::write(
            Model::sidecar_path(&v2),
            text.replace(
                &format!("\"format_version\": {FORMAT_VERSION}"),
                "\"format_version\": 99",
            ),
        )
        .expect("write");
        assert!(matches!(
            Model::load(&v2, &dev),
            Err(ModelError::UnsupportedFormat {
                found_version: 99,
                ..
            })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn tiny_model_learns_a_toy_target() {
        use candle_nn::Optimizer;
        let dev = Device::Cpu;
        let cfg = ModelConfig::tiny();
        let model = Model::new(cfg.clone(), &dev, 3).expect("model");
        let n = 256;
        let (xyz, nrm) = toy_cloud(3, n);
        let idx = knn(&xyz, cfg.k).expect("knn");
        let pts = cloud_tensor(&xyz, &nrm, &dev).expect("tensor");
        // Class 1 where x > 0, class 0 elsewhere.
        let labels: Vec<u32> = xyz.iter().map(|p| u32::from(p[0] > 0.0)).collect();
        let labels = Tensor::from_vec(labels, n, &dev).expect("labels");
        let mut opt = candle_nn::AdamW::new(
            model.vars(),
            candle_nn::ParamsAdamW {
                lr: 1e-2,
                ..Default::default()
            },
        )
        .expect("opt");
        let mut losses = Vec::new();
        for _ in 0..40 {
            let out = model.forward(&pts, &idx).expect("forward");
            let loss = candle_nn::loss::cross_entropy(&out.class_logits, &labels).expect("loss");
            losses.push(loss.to_scalar::<f32>().expect("scalar"));
            opt.backward_step(&loss).expect("step");
        }
        let (first, last) = (losses[0], losses[losses.len() - 1]);
        eprintln!(
            "toy loss {first:.4} -> {last:.4} over {} AdamW steps",
            losses.len()
        );
        assert!(
            last < 0.5 * first && last < 0.5,
            "loss {first} -> {last}: {losses:?}"
        );
    }

    #[test]
    fn part_affordance_is_pose_invariant_through_pose_fit() {
        use crate::pose::{RansacConfig, Similarity, fit_ransac};
        let dev = Device::Cpu;
        let model = Model::new(ModelConfig::tiny(), &dev, 5).expect("model");
        let mut rng = SplitMix64::new(9);
        let npcs: Vec<[f64; 3]> = (0..200)
            .map(|_| [0; 3].map(|_| rng.uniform(-0.5, 0.5)))
            .collect();
        let (c, s) = (0.6f64.cos(), 0.6f64.sin());
        let poses = [
            Similarity::IDENTITY,
            Similarity {
                scale: 0.4,
                rotation: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
                translation: [0.2, -0.1, 1.3],
            },
        ];
        let mut scores = Vec::new();
        for pose in &poses {
            let observed: Vec<[f64; 3]> = npcs.iter().map(|&p| pose.apply(p)).collect();
            let fit = fit_ransac(&npcs, &observed, &RansacConfig::default()).expect("fit");
            let canonical: Vec<f32> = observed
                .iter()
                .flat_map(|&y| fit.transform.apply_inverse(y).map(|v| v as f32))
                .collect();
            let t = Tensor::from_vec(canonical, (npcs.len(), 3), &dev).expect("tensor");
            let aff = model
                .point_affordance(&t, PartClass::HingeDoor)
                .expect("affordance");
            scores.push(
                aff.score
                    .flatten_all()
                    .and_then(|s| s.to_vec1::<f32>())
                    .expect("scores"),
            );
        }
        let worst = scores[0]
            .iter()
            .zip(&scores[1])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "scores differ by {worst}");
    }
}
