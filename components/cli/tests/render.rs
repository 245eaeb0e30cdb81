//! `parta render` through the real binary: the files it writes and its errors.

use std::process::Command;

fn out_dir(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("parta-render-{name}-{}", std::process::id()))
}

#[test]
fn writes_depth_labels_and_cloud_of_the_scene() {
    let out = out_dir("ok");
    let run = Command::new(env!("CARGO_BIN_EXE_parta"))
        .args([
            "render",
            "--category",
            "oven",
            "--split",
            "test",
            "--object-seed",
            "2",
        ])
        .args(["--width", "200", "--height", "150", "--out"])
        .arg(&out)
        .output()
        .expect("run");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let depth = image::open(out.join("depth.png"))
        .expect("depth.png")
        .into_luma16();
    assert_eq!(depth.dimensions(), (200, 150));
    assert!(depth.pixels().any(|p| p.0[0] > 0), "the object is in view");
    let labels = image::open(out.join("labels.png"))
        .expect("labels.png")
        .into_rgb8();
    assert!(
        labels.pixels().any(|p| p.0 != [0, 0, 0]),
        "parts are labelled"
    );

    let ply = std::fs::read_to_string(out.join("cloud.ply")).expect("cloud.ply");
    let vertices: usize = ply
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|n| n.parse().ok())
        .expect("vertex count");
    let body = ply.split("end_header\n").nth(1).expect("body");
    assert_eq!(body.lines().count(), vertices);
    assert!(vertices > 500, "{vertices} points");
    assert!(out.join("object.json").exists());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn unknown_category_is_an_error_naming_the_flag() {
    let run = Command::new(env!("CARGO_BIN_EXE_parta"))
        .args(["render", "--category", "spaceship", "--out"])
        .arg(out_dir("bad"))
        .output()
        .expect("run");
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("--category") && stderr.contains("spaceship"),
        "{stderr}"
    );
}
