//! Every run configuration in `configs/` and `configs/large/` parses with the shared schema.

use run_config::RunConfig;
use std::path::Path;

#[test]
fn every_config_file_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut names = Vec::new();
    let entries = std::fs::read_dir(&dir)
        .unwrap()
        .chain(std::fs::read_dir(dir.join("large")).unwrap());
    for entry in entries {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cfg = RunConfig::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let stem = path.file_stem().unwrap().to_string_lossy().to_string();
            assert_eq!(cfg.run.name, stem, "{}", path.display());
            names.push(stem);
        }
    }
    for want in [
        "mono37",
        "mono100",
        "mono200",
        "mono500",
        "mono1000",
        "bi860",
        "bi1047",
        "mono1600",
        "poly1449",
        "poly1164",
        "mono102400",
        "mono147000",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "configs/{want}.toml missing"
        );
    }
}
