//! Every weights file the repository ships loads with its sidecar and perceives a cloud:
//! `launch/` and `parta eval` point at them (docs/results.md names each one's command), so a
//! file that no longer matches the model's format must fail here, not in an evaluation.

use std::path::PathBuf;

use parta_model::infer::{CloudView, Perception, PerceptionConfig};
use parta_model::net::ViewFrame;

mod common;
use common::{CABINET_CAMERA, cabinet_cloud};

fn weights_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../weights")
}

#[test]
fn every_shipped_weights_file_loads_and_scores_every_point() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(weights_dir())
        .expect("weights/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .collect();
    files.sort();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for shipped in [
        "parta-small",
        "parta-feature-residual",
        "parta-open-mixed",
        "parta-scenes",
        "parta-affordance",
        "parta-scenes-camera",
        "parta-affordance-camera",
        "m-where2act",
    ] {
        assert!(names.iter().any(|n| n == shipped), "{shipped} in {names:?}");
    }
    let (positions, normals) = cabinet_cloud();
    let cloud = CloudView {
        positions: &positions,
        normals: &normals,
        camera: CABINET_CAMERA,
    };
    for file in &files {
        let perception = Perception::load(file, PerceptionConfig::default())
            .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        // The name says the axes: the launch file's world frame, or the camera's.
        let camera_named = file
            .file_stem()
            .is_some_and(|s| s.to_string_lossy().ends_with("-camera"));
        let frame = perception.model().config().view_frame;
        assert_eq!(
            frame == ViewFrame::Camera,
            camera_named,
            "{}: {frame:?}",
            file.display()
        );
        let segmentation = perception.segment(cloud).expect("segment");
        assert_eq!(segmentation.point_class.len(), positions.len());
        let affordance = perception
            .affordance(cloud, &segmentation)
            .expect("affordance");
        assert_eq!(
            affordance.points.len(),
            positions.len(),
            "{}",
            file.display()
        );
        assert_eq!(affordance.parts.len(), segmentation.parts.len());
        let members = segmentation
            .point_instance
            .iter()
            .filter(|&&i| i >= 0)
            .count();
        // The segmentation heads of the method's weights find the door and its handle;
        // m-where2act's are untrained (its parts come from the sim at test time).
        if !perception.model().has_point_level_head() {
            assert!(
                !segmentation.parts.is_empty() && members > 0,
                "{}: no part",
                file.display()
            );
        }
        let mut scored = 0;
        for (p, instance) in affordance.points.iter().zip(&segmentation.point_instance) {
            for (score, direction) in p.score.iter().zip(&p.direction) {
                assert!(
                    (0.0..=1.0).contains(score),
                    "{}: score {:?}",
                    file.display(),
                    p.score
                );
                let norm = direction.iter().map(|c| c * c).sum::<f32>().sqrt();
                if *instance >= 0 {
                    assert!((norm - 1.0).abs() < 1e-3, "{}: direction", file.display());
                }
            }
            scored += usize::from(p.score.iter().any(|&s| s > 0.0));
        }
        assert!(scored > 0, "{}: every score is 0", file.display());
    }
}
