//! `parta collect` killed with SIGKILL mid-run, then run again, writes the same files as an
//! uninterrupted run: finished shards are kept, the unfinished one is redone.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const ARGS: [&str; 10] = [
    "--preset",
    "tiny",
    "--scenes",
    "8",
    "--points",
    "4",
    "--shard-size",
    "1",
    "--seed",
    "11",
];

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("parta-collect-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn collect(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_parta"));
    c.arg("collect").args(ARGS).arg("--out").arg(out);
    c
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .expect("dataset dir")
        .map(|e| e.expect("entry").path())
        .map(|p| {
            let name = p.file_name().expect("name").to_string_lossy().into_owned();
            (name, std::fs::read(&p).expect("read"))
        })
        .collect();
    out.sort();
    out
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes() {
    let whole = dir("whole");
    assert!(collect(&whole).status().expect("run").success());

    let killed = dir("killed");
    let mut child = collect(&killed).spawn().expect("spawn");
    let first_shard = killed.join("shard-00000.safetensors");
    let until = Instant::now() + Duration::from_secs(60);
    while !first_shard.exists() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.kill();
    let status = child.wait().expect("wait");
    let interrupted = !status.success();
    let resumed = collect(&killed).output().expect("resume");
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    if interrupted {
        let text = String::from_utf8_lossy(&resumed.stdout);
        assert!(
            !text.contains(" 0 kept"),
            "the resumed run kept no shard: {text}"
        );
    }
    assert_eq!(
        files(&whole),
        files(&killed),
        "interrupted + resumed differs from whole"
    );
    let _ = std::fs::remove_dir_all(whole);
    let _ = std::fs::remove_dir_all(killed);
}
