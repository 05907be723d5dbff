//! One way for a network to reach the dryer (issue 19): `pnm-proc network` then `pnm-proc dry`
//! on the packing of a coupled run give that run's `drying.csv` and `profiles.csv` byte for
//! byte. (They differed when `dry` re-read the CSV exports and took the aggregate height from a
//! key `network.json` does not have: its profiles were normalised by the spread of the pore
//! heights instead.)

use integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `configs/mono37.toml`, coupled every 0.1 of saturation (the drying is the same as with a
/// coupling step per pore, the DEM relaxes only ~11 times), the boundary-layer packing made
/// absolute (the orchestrator hands serve a copy of the config in the results directory) and the
/// relaxation bounded as in `coupled_run.rs`, so the debug suite stays short.
fn config(dir: &Path) -> PathBuf {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let text = std::fs::read_to_string(configs.join("mono37.toml")).expect("mono37.toml");
    let relative = "boundary_layer_packing = \"packings/mono100.csv\"";
    assert!(text.contains(relative), "mono37.toml names its BL packing");
    let bl = configs
        .join("packings/mono100.csv")
        .canonicalize()
        .expect("BL packing");
    let text = text.replace(relative, &format!("boundary_layer_packing = {bl:?}"))
        + "\n[coupling]\nsaturation_interval = 0.1\n\n[dem]\nmax_iterations = 20000\n";
    let path = dir.join("mono37.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

fn pnm_proc(args: &[&Path]) {
    let output = Command::new(workspace_binary("pnm-proc"))
        .args(args)
        .output()
        .expect("run pnm-proc");
    assert!(
        output.status.success(),
        "pnm-proc {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn network_then_dry_gives_the_coupled_runs_drying_and_profiles() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = config(dir.path());
    let coupled = dir.path().join("coupled");
    let finished = run_orchestrator(&config, &coupled, &unique_run_id("net-dry"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);

    let (net, dried) = (dir.path().join("net"), dir.path().join("dry"));
    let packing = coupled.join("packing/packing.csv");
    pnm_proc(&[
        Path::new("network"),
        Path::new("--packing"),
        &packing,
        Path::new("--config"),
        &config,
        Path::new("--out"),
        &net,
    ]);
    pnm_proc(&[
        Path::new("dry"),
        Path::new("--network"),
        &net,
        Path::new("--config"),
        &config,
        Path::new("--out"),
        &dried,
    ]);
    for name in ["drying.csv", "profiles.csv"] {
        let (a, b) = (read(&coupled.join(name)), read(&dried.join(name)));
        assert!(a.len() > 1000, "{name}: {} bytes", a.len());
        assert!(
            a == b,
            "{name} of network + dry differs from the coupled run's"
        );
    }
}
