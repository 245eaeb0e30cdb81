//! Perception is a pure function of the cloud and the weights: the same cloud gives
//! bit-identical segmentation and affordance every time, whatever else the machine runs. A
//! lockstep episode depends on it (issue 11); candle's CPU kernels and the matmuls spread work
//! over threads, which is allowed only while no reduction order depends on their timing.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use parta_model::infer::{CloudView, Perception, PerceptionConfig};

mod common;
use common::{CABINET_CAMERA, cabinet_cloud};

fn shipped_weights() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../weights/parta-small.safetensors")
}

fn perceive(perception: &Perception, cloud: CloudView<'_>) -> String {
    let segmentation = perception.segment(cloud).expect("segment");
    let affordance = perception
        .affordance(cloud, &segmentation)
        .expect("affordance");
    // Debug prints floats in round-trip form: equal strings are equal bits.
    format!("{segmentation:?}\n{affordance:?}")
}

#[test]
fn perception_is_bit_identical_across_runs_and_under_load() {
    let perception =
        Perception::load(&shipped_weights(), PerceptionConfig::default()).expect("weights");
    let (positions, normals) = cabinet_cloud();
    let cloud = CloudView {
        positions: &positions,
        normals: &normals,
        camera: CABINET_CAMERA,
    };
    let (other_positions, other_normals) = {
        let (mut p, n) = cabinet_cloud();
        p.iter_mut().for_each(|p| p[2] += 0.1);
        (p, n)
    };
    let other = CloudView {
        positions: &other_positions,
        normals: &other_normals,
        camera: CABINET_CAMERA,
    };
    let parts = perception.segment(cloud).expect("segment").parts.len();
    assert!(
        parts >= 2,
        "the cloud must exercise clustering, pose fitting and the part heads: {parts} parts"
    );
    let reference = perceive(&perception, cloud);
    // Two busy threads compete with candle's and gemm's workers for the 2 cores.
    let stop = Arc::new(AtomicBool::new(false));
    let load: Vec<_> = (0..2)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_add(1));
                }
            })
        })
        .collect();
    let mut differing = 0;
    for round in 0..40 {
        // Another cloud in between: nothing may carry over from one frame to the next.
        if round % 2 == 1 {
            perceive(&perception, other);
        }
        if perceive(&perception, cloud) != reference {
            differing += 1;
        }
    }
    stop.store(true, Ordering::Relaxed);
    for t in load {
        t.join().expect("load thread");
    }
    assert_eq!(
        differing, 0,
        "{differing} of 40 runs differed from the first"
    );
}
