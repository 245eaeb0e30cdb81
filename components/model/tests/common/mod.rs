//! What the model's integration tests share.

/// Where the camera that sees [`cabinet_cloud`] stands (m): in front and a little to the side.
pub const CABINET_CAMERA: [f32; 3] = [1.8, -0.4, 1.1];

/// A cabinet front seen from +x: a door panel, a bar handle on it and a side wall, with a
/// little deterministic jitter (2048 points).
pub fn cabinet_cloud() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let (mut positions, mut normals) = (Vec::new(), Vec::new());
    while positions.len() < 2048 {
        let (a, b, j) = (uniform(), uniform(), 0.002 * (uniform() - 0.5));
        match positions.len() % 8 {
            0..=4 => {
                positions.push([0.3 + j, -0.3 + 0.6 * a, 0.2 + 0.6 * b]);
                normals.push([1.0, 0.0, 0.0]);
            }
            5 => {
                positions.push([0.34 + j, 0.2 + 0.01 * a, 0.4 + 0.2 * b]);
                normals.push([1.0, 0.0, 0.0]);
            }
            _ => {
                positions.push([-0.2 + 0.5 * a, -0.3 + j, 0.2 + 0.6 * b]);
                normals.push([0.0, -1.0, 0.0]);
            }
        }
    }
    (positions, normals)
}
