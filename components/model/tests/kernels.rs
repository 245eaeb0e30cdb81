//! The shipped weights give the same outputs with the custom ops as with stock candle, bit for
//! bit: the ops change speed, not results or decisions (`parta_model::ops`).

use std::path::PathBuf;

use candle_core::{Device, Tensor};
use parta_model::infer::{CloudView, Perception, PerceptionConfig};
use parta_model::knn::knn;
use parta_model::net::{Model, cloud_tensor};
use parta_model::ops::Kernels;
use parta_model::rng::SplitMix64;
use parta_schemas::PartClass;

fn shipped_weights() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../weights/parta-small.safetensors")
}

/// A cabinet-like cloud: a front panel with a raised handle, 2048 points, metres.
fn cloud() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut rng = SplitMix64::new(42);
    let mut xyz = Vec::new();
    let mut normals = Vec::new();
    for i in 0..2048 {
        let (x, y) = (rng.uniform(-0.3, 0.3), rng.uniform(0.1, 0.8));
        let on_handle = i % 10 == 0;
        let z = if on_handle { 0.03 } else { 0.0 } + 0.001 * rng.normal();
        let (x, y) = if on_handle {
            (0.25 + 0.01 * rng.normal(), y * 0.3 + 0.3)
        } else {
            (x, y)
        };
        xyz.push([x as f32, y as f32, (1.2 + z) as f32]);
        normals.push([0.0, 0.0, -1.0]);
    }
    (xyz, normals)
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
fn shipped_weights_give_the_same_outputs_with_fused_and_stock_kernels() {
    let dev = Device::Cpu;
    let fused = Model::load(&shipped_weights(), &dev).expect("shipped weights");
    assert_eq!(fused.kernels(), Kernels::Fused);
    let stock = Model::load(&shipped_weights(), &dev)
        .expect("shipped weights")
        .with_kernels(Kernels::Stock);
    let (xyz, normals) = cloud();
    let idx = knn(&xyz, fused.config().k).expect("knn");
    let pts = cloud_tensor(&xyz, &normals, &dev).expect("tensor");
    let (a, b) = (
        fused.forward(&pts, &idx).expect("fused"),
        stock.forward(&pts, &idx).expect("stock"),
    );
    for (name, x, y) in [
        ("class logits", &a.class_logits, &b.class_logits),
        ("npcs", &a.npcs, &b.npcs),
        ("offsets", &a.offsets, &b.offsets),
        ("features", &a.features, &b.features),
    ] {
        let d = max_abs_diff(x, y);
        assert!(
            d == 0.0,
            "{name}: fused and stock differ by {d} (they are bit-identical)"
        );
    }
    for class in [PartClass::HingeDoor, PartClass::SliderDrawer] {
        let (pa, pb) = (
            fused.point_affordance(&a.npcs, class).expect("fused"),
            stock.point_affordance(&a.npcs, class).expect("stock"),
        );
        assert!(max_abs_diff(&pa.score, &pb.score) == 0.0);
        assert!(max_abs_diff(&pa.direction, &pb.direction) == 0.0);
        assert!(max_abs_diff(&pa.part_score, &pb.part_score) == 0.0);
        let (ra, rb) = (
            fused.residual(&pts, &pa.score).expect("fused"),
            stock.residual(&pts, &pa.score).expect("stock"),
        );
        assert!(max_abs_diff(&ra, &rb) == 0.0);
    }
    // Through the inference API: the same classes, instances and best points.
    let view = CloudView {
        positions: &xyz,
        normals: &normals,
        camera: [2.0, 0.0, 1.0],
    };
    let (pf, ps) = (
        Perception::from_model(fused, PerceptionConfig::default()),
        Perception::from_model(stock, PerceptionConfig::default()),
    );
    let (sf, ss) = (
        pf.segment(view).expect("fused"),
        ps.segment(view).expect("stock"),
    );
    assert_eq!(sf.point_class, ss.point_class);
    assert_eq!(sf.point_instance, ss.point_instance);
    let (af, as_) = (
        pf.affordance(view, &sf).expect("fused"),
        ps.affordance(view, &ss).expect("stock"),
    );
    assert_eq!(
        af.parts.iter().map(|p| p.best_point).collect::<Vec<_>>(),
        as_.parts.iter().map(|p| p.best_point).collect::<Vec<_>>()
    );
}
