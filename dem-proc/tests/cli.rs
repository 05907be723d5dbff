//! `dem-proc generate`: outputs and clear failures with non-zero exit codes.

use std::process::Command;

fn dem_proc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dem-proc"))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dem-proc-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run_with(name: &str, toml: &str) -> (std::process::Output, std::path::PathBuf) {
    let dir = temp_dir(name);
    let cfg = dir.join("run.toml");
    std::fs::write(&cfg, toml).unwrap();
    let out = dem_proc()
        .arg("generate")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    (out, dir)
}

#[test]
fn writes_csv_and_json() {
    let (out, dir) = run_with(
        "ok",
        "[run]\nname = \"t\"\nseed = 3\n[packing]\nparticles = 37\n",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let packing = protocol::packing::Packing::read(&dir.join("out/packing.csv")).unwrap();
    assert_eq!(packing.len(), 37);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/packing.json")).unwrap())
            .unwrap();
    assert_eq!(json["particles"], 37);
    assert_eq!(json["seed"], 3);
    assert!(json["porosity"]["definition"]
        .as_str()
        .unwrap()
        .contains("wall box"));
    assert!(json["bonds_at_detection_factor_1"].as_u64().unwrap() > 0);
}

#[test]
fn bad_inputs_fail_with_a_named_reason() {
    for (name, toml, needle) in [
        ("negative", "[packing]\nwidth = -3e-3\n", "packing.width"),
        ("zero", "[packing]\nparticles = 0\n", "packing.particles"),
        ("zero-height", "[packing]\nheight = 0.0\n", "packing.height"),
        ("zero-tiles", "[packing]\ntiles = 0\n", "packing.tiles"),
        ("unknown", "[packing]\nparticels = 10\n", "particels"),
        (
            "too-big",
            "[packing]\nparticles = 1\nwidth = 1e-3\ndepth = 1e-3\nheight = 10e-3\n",
            "do not fit",
        ),
        (
            "too-dense",
            "[packing]\nparticles = 200\ninitial_porosity = 0.4\nplacement_min_scale = 1.0\nplacement_attempts = 2000\n",
            "could be placed",
        ),
    ] {
        let (out, _) = run_with(name, toml);
        assert!(!out.status.success(), "{name} must fail");
        assert_eq!(out.status.code(), Some(3), "{name}");
        let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
        assert!(text.contains(needle), "{name}: {text}");
    }
    let out = dem_proc()
        .args(["generate", "/nonexistent/run.toml", "--out", "/tmp/x"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
}

#[test]
fn same_seed_writes_byte_identical_files() {
    let toml = "[run]\nname = \"t\"\nseed = 9\n[packing]\nparticles = 37\n";
    let (a, dir_a) = run_with("same-a", toml);
    let (b, dir_b) = run_with("same-b", toml);
    assert!(a.status.success() && b.status.success());
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join("out").join(f)).unwrap();
    assert_eq!(read(&dir_a, "packing.csv"), read(&dir_b, "packing.csv"));
    assert_eq!(read(&dir_a, "packing.json"), read(&dir_b, "packing.json"));
}

#[test]
fn a_tiled_box_is_written_with_its_tiling_and_stage_times() {
    let toml = "[run]\nname = \"t\"\nseed = 9\n[packing]\nparticles = 37\ntiles = 2\n";
    let (out, dir) = run_with("tiled", toml);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("out").join("packing.csv")).unwrap();
    assert_eq!(csv.lines().filter(|l| !l.starts_with("id")).count(), 8 * 37);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out").join("packing.json")).unwrap())
            .unwrap();
    assert_eq!(json["particles"], 8 * 37);
    assert_eq!(json["tiling"]["tiles"], 2);
    assert_eq!(json["packing_config"]["tiles"], 2);
    let log = String::from_utf8_lossy(&out.stderr);
    for stage in ["box", "mirror", "relaxation", "write"] {
        assert!(
            log.lines()
                .any(|l| l.starts_with(stage) && l.contains("s CPU")),
            "{stage}: {log}"
        );
    }
}

#[test]
fn an_output_directory_that_cannot_be_made_fails_with_exit_1_naming_the_file() {
    let dir = temp_dir("unwritable");
    let cfg = dir.join("run.toml");
    std::fs::write(
        &cfg,
        "[run]\nname = \"t\"\nseed = 3\n[packing]\nparticles = 37\n",
    )
    .unwrap();
    // A file where the output directory should be.
    let blocker = dir.join("file");
    std::fs::write(&blocker, "").unwrap();
    let out = dem_proc()
        .arg("generate")
        .arg(&cfg)
        .arg("--out")
        .arg(blocker.join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        text.contains("cannot write") && text.contains("packing.csv"),
        "{text}"
    );
}
