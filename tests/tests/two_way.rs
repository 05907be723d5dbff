//! Two-way coupling with the real `pnm-proc` (model.md section 9) on Mono 37, against the DEM
//! of a prescribed displacement field (`test-dem --echo-packing [--move ...]`): unmoved
//! particles give the one-way results byte for byte; moved ones flip cells, the liquid ledger
//! balances at every step and is reported, and reruns repeat bit for bit.

use integration_tests::*;
use pnm::network::compare::compare;
use pnm::network::update::from_scratch;
use pnm::network::PoreNetwork;
use protocol::packing::Packing;
use std::path::{Path, PathBuf};

/// `configs/mono37.toml` in `mode` with `test-dem` as the DEM (flags `dem_args`) and
/// `extra` TOML lines, written into `dir` (the shared builder of `integration_tests`).
fn config(dir: &Path, name: &str, mode: &str, dem_args: &[&str], extra: &str) -> PathBuf {
    let mut overrides: toml::Table = toml::from_str(&format!(
        "[coupling]\nmode = {mode:?}\n[processes.dem]\nprogram = {:?}\nargs = {:?}\n",
        workspace_binary("test-dem").display().to_string(),
        dem_args,
    ))
    .expect("overrides");
    let extra: toml::Table = toml::from_str(extra).expect("extra toml");
    for (section, values) in extra {
        let t = overrides
            .entry(section)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        for (k, v) in values.as_table().expect("section") {
            t.as_table_mut()
                .expect("table")
                .insert(k.clone(), v.clone());
        }
    }
    mono37_config(dir, name, &toml::to_string(&overrides).expect("toml"))
}

fn run_ok(config: &Path, out: &Path, tag: &str) {
    let finished = run_orchestrator(config, out, &unique_run_id(tag));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
}

fn assert_same_files(a: &Path, b: &Path, what: &str) {
    let (fa, fb) = (results_files(a), results_files(b));
    assert_eq!(
        fa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        fb.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs: {what}");
    }
}

fn updates(out: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&out.join("pnm-proc/network_updates.json")))
        .expect("network_updates.json")
}

/// A DEM whose particles never leave the packing: the two-way run is the one-way run, every
/// results file byte for byte (drying.csv's two-way columns are zero in both).
#[test]
fn unmoved_particles_give_the_one_way_results_byte_for_byte() {
    let dir = tempfile::tempdir().expect("tempdir");
    let outs = [dir.path().join("one"), dir.path().join("two")];
    for (out, mode) in outs.iter().zip(["one-way", "two-way"]) {
        let cfg = config(dir.path(), mode, mode, &["--echo-packing"], "");
        run_ok(&cfg, out, mode);
    }
    assert_same_files(&outs[0], &outs[1], "zero displacement changed the results");
    assert!(!outs[0].join("pnm-proc/network_updates.json").exists());
    let u = updates(&outs[1]);
    assert_eq!(u["updates"], 0);
    assert_eq!(u["liquid_adjustment_kg"], 0.0);
    let damage: serde_json::Value =
        serde_json::from_str(&read(&outs[0].join("damage.json"))).expect("damage.json");
    assert_eq!(
        damage["network_following"]["flips"], 0,
        "zeros in one-way runs"
    );
    let header = read(&outs[1].join("drying.csv"));
    assert!(header
        .lines()
        .next()
        .expect("header")
        .ends_with(",liquid_adjustment_kg,topology_changes"));
}

/// The five highest particles pushed by about 55 um (0.1 of a radius) over 20 coupling steps: cells flip, drying.csv
/// counts the topology changes and carries the ledger the summary reports, the balance holds
/// to 1e-9 after every update and step, and a rerun repeats every results file bit for bit.
#[test]
fn moved_particles_flip_cells_and_the_ledger_balances() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The five highest particles of the Mono 37 packing, beside the first pores to empty: their
    // moves change the void of the liquid cluster against that of gas pores, so the transfer
    // must clamp and book a ledger (moves deep inside a full cluster only shift its liquid).
    let moves = [
        "35:4e-5,-3e-5,2e-5",
        "15:-4e-5,2e-5,3e-5",
        "28:3e-5,4e-5,-2e-5",
        "23:-2e-5,-4e-5,-3e-5",
        "18:3e-5,-2e-5,4e-5",
    ];
    let mut args = vec!["--echo-packing", "--move-from-step", "5"];
    args.extend(["--move-ramp-steps", "20"]);
    for m in &moves {
        args.extend(["--move", m]);
    }
    let cfg = config(
        dir.path(),
        "moved",
        "two-way",
        &args,
        // 40 coupling steps hold the ramp (steps 5 to 24) and keep the debug-build suite short.
        "[network]\ndisplacement_threshold_m = 0.0\n[coupling]\nmax_steps = 40\n",
    );
    let outs = [dir.path().join("a"), dir.path().join("b")];
    for (out, tag) in outs.iter().zip(["moved-a", "moved-b"]) {
        run_ok(&cfg, out, tag);
    }
    assert_same_files(&outs[0], &outs[1], "two runs of one two-way config");

    let u = updates(&outs[0]);
    eprintln!("{u:#}");
    let count = |k: &str| u[k].as_u64().unwrap_or_else(|| panic!("{k}: {u}"));
    assert_eq!(count("updates"), 20, "one update per ramp step");
    assert!(count("topology_changes") > 0, "{u}");
    assert!(count("flips") + count("rebuilds") > 0, "{u}");
    assert!(u["largest_balance_error"].as_f64().expect("balance") < 1e-9);
    let ledger = u["liquid_adjustment_kg"].as_f64().expect("ledger");
    assert!(u["liquid_adjustment_relative"].as_f64().expect("rel") < 1e-2);

    let text = read(&outs[0].join("drying.csv"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (adj, topo) = (col("liquid_adjustment_kg"), col("topology_changes"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let changes: u64 = rows
        .iter()
        .map(|r| r[topo].parse::<u64>().expect("n"))
        .sum();
    assert_eq!(changes, count("topology_changes"));
    let last: f64 = rows.last().expect("rows")[adj].parse().expect("kg");
    // serde_json's default float parsing is not correctly rounded (it may miss by an ulp);
    // the CSV's `{:e}` text parses exactly.
    assert!(
        (last - ledger).abs() <= 2.0 * f64::EPSILON * ledger.abs(),
        "the last row carries the whole ledger: {last:e} vs {ledger:e}"
    );
    assert!(last != 0.0);
    // damage.json and run.json repeat the totals.
    let damage: serde_json::Value =
        serde_json::from_str(&read(&outs[0].join("damage.json"))).expect("damage.json");
    let following = &damage["network_following"];
    for k in ["updates", "flips", "rebuilds", "topology_changes"] {
        assert_eq!(following[k], u[k], "damage.json {k}");
    }
    // The orchestrator copies the ledger through serde_json, whose default float parsing may
    // miss by an ulp (see above).
    let near = |a: &serde_json::Value| {
        let a = a.as_f64().expect("kg");
        (a - ledger).abs() <= 2.0 * f64::EPSILON * ledger.abs()
    };
    assert!(near(&following["liquid_adjustment_kg"]), "{following}");
    let run: serde_json::Value =
        serde_json::from_str(&read(&outs[0].join("run.json"))).expect("run.json");
    let copied = &run["network_updates"];
    for k in [
        "updates",
        "flips",
        "rebuilds",
        "topology_changes",
        "checked_facets",
    ] {
        assert_eq!(copied[k], u[k], "run.json {k}");
    }
    assert!(near(&copied["liquid_adjustment_kg"]), "{copied}");
    let log = peer_log(&outs[0], "pnm-proc");
    assert!(
        log.contains("the pore network followed the DEM positions"),
        "{log}"
    );

    // The network pnm-proc ends with is the from-scratch network of the moved packing in the
    // walls and boundary layer of the initial one (they stay, model.md section 9; the ramp is
    // over long before the last step, so every move is complete).
    let last = PoreNetwork::read_binary(&outs[0].join("pnm-proc/network_final.bin"))
        .expect("network_final.bin");
    let packing = Packing::read(&outs[0].join("packing/packing.csv")).expect("packing.csv");
    let run_cfg = run_config::RunConfig::read(&outs[0].join("config.toml")).expect("config.toml");
    let bl = Packing::read(Path::new(&run_cfg.network.boundary_layer_packing)).expect("BL");
    let initial = PoreNetwork::build(&packing, &run_cfg.network, Some(&bl)).expect("network");
    let mut moved = packing.spheres().to_vec();
    for m in &moves {
        let (id, by) = m.split_once(':').expect("id:vector");
        let by: Vec<f64> = by.split(',').map(|x| x.parse().expect("f64")).collect();
        let s = &mut moved[id.parse::<usize>().expect("id")];
        for (x, d) in s.centre.iter_mut().zip(&by) {
            *x += d;
        }
    }
    let main = last.main_sphere_count as usize;
    assert_eq!(main, moved.len());
    for (i, (a, b)) in last.spheres[..main].iter().zip(&moved).enumerate() {
        assert_eq!(
            (a.centre, a.radius),
            (b.centre, b.radius),
            "sphere {i} follows the DEM"
        );
    }
    assert_eq!(
        last.spheres[main..],
        initial.spheres[main..],
        "the boundary layer stays"
    );
    assert_eq!(
        (last.box_min, last.box_max),
        (initial.box_min, initial.box_max)
    );
    let scratch = from_scratch(&last, &run_cfg.network).expect("from-scratch network");
    let d = compare(&last, &scratch).expect("the same cells");
    assert!(d.relative < 1e-12, "{} at {}", d.relative, d.at);
}
