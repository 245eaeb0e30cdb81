//! Why a frame produced no cloud: [`FrameError`].

/// Why [`Sensor::process`](crate::Sensor::process) refused a frame. Every variant is about the
/// frame's content; the caller drops the frame and goes on with the next one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// A focal length is not finite and > 0, or the principal point is not finite.
    #[error("bad intrinsics: {reason} (fx={fx}, fy={fy}, cx={cx}, cy={cy} px)")]
    BadIntrinsics {
        /// What is wrong.
        reason: &'static str,
        /// Focal length x, pixels.
        fx: f64,
        /// Focal length y, pixels.
        fy: f64,
        /// Principal point x, pixels.
        cx: f64,
        /// Principal point y, pixels.
        cy: f64,
    },
    /// `world_from_camera` is not finite or its quaternion is not of unit norm (within 1e-3).
    #[error("bad camera pose world_from_camera: {reason}")]
    BadPose {
        /// What is wrong.
        reason: &'static str,
    },
    /// The header says the image has no pixels.
    #[error("empty image: {width}x{height} pixels")]
    EmptyImage {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// The image has more pixels than the sensor indexes (2^24).
    #[error("image of {width}x{height} pixels exceeds the supported {max} pixels")]
    ImageTooLarge {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Most pixels supported.
        max: u64,
    },
    /// The depth payload's length is not `width * height`.
    #[error(
        "wrong depth length: header says {width}x{height} = {expected} pixels, payload has {actual}"
    )]
    WrongLength {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// `width * height`.
        expected: u64,
        /// Depth values received.
        actual: usize,
    },
    /// The label image's size differs from the depth image's.
    #[error(
        "label frame size mismatch: depth is {depth_width}x{depth_height}, labels are \
         {label_width}x{label_height} with {label_len} ids"
    )]
    LabelSizeMismatch {
        /// Depth image width, pixels.
        depth_width: u32,
        /// Depth image height, pixels.
        depth_height: u32,
        /// Label image width, pixels.
        label_width: u32,
        /// Label image height, pixels.
        label_height: u32,
        /// Label ids received.
        label_len: usize,
    },
    /// No pixel has a depth return (every value is NaN, infinite, zero or negative).
    #[error("no depth return in any of the {pixels} pixels (all NaN, zero or negative)")]
    NoDepth {
        /// Pixels in the image.
        pixels: usize,
    },
    /// Pixels had depth, but none of them is inside the depth range and the workspace box.
    #[error(
        "no point left after the workspace crop: {valid_pixels} pixels had depth, none within \
         {min_depth_m}..{max_depth_m} m and inside the workspace box"
    )]
    EmptyWorkspace {
        /// Pixels with a depth return.
        valid_pixels: usize,
        /// Depth range, m.
        min_depth_m: f32,
        /// Depth range, m.
        max_depth_m: f32,
    },
    /// Points were in the workspace, but none had a valid normal (isolated pixels only).
    #[error("none of the {in_workspace} points in the workspace has a valid normal")]
    NoNormals {
        /// Points inside the workspace.
        in_workspace: usize,
    },
}
